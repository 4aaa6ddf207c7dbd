// run.cpp: `bakefarm-worker run`: the daemon's command line (the worker token from a file or
// the environment, never left in the process list), then run_daemon (worker/daemon.h).
#include "cmd/commands.h"
#include "util/check.h"
#include "util/flags.h"
#include "util/log.h"
#include "worker/daemon.h"

#include <sys/stat.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <string>

namespace bakefarm {
namespace {

namespace fs = std::filesystem;

const char* kRunUsage =
    "usage: bakefarm-worker run --server URL [--token-file PATH] [--name NAME] [--cache DIR] [--threads N]\n"
    "                           [--once] [--wait S] [--grace S] [--scenes N]\n"
    "                           [--backoff-initial S] [--backoff-max S] [--max-batch N]\n"
    "\n"
    "The farm worker (docs/protocol.md): registers with the scheduler, leases jobs (long poll),\n"
    "downloads zone inputs by hash into the cache, bakes with all cores while a thread\n"
    "heartbeats, spools each result to disk and uploads it, and loops. Logs are JSON lines on\n"
    "stderr. SIGTERM finishes the current job if it ends within the grace period, otherwise\n"
    "signs off (the lease returns to the queue); a second SIGTERM stops at once. Results\n"
    "spooled by an earlier run are uploaded first. A heartbeat answered 409 or \"abort\" drops\n"
    "the job, its upload included, and the worker leases again.\n"
    "  --server URL          scheduler base URL, e.g. http://127.0.0.1:8000\n"
    "  --token-file PATH     file holding the farm's worker token (mode 0600); or set the\n"
    "                        environment variable BAKEFARM_WORKER_TOKEN\n"
    "  --token TOKEN         the token itself: visible to every user in the process list until\n"
    "                        the worker starts (kept for old scripts; prefer the two above)\n"
    "  --name NAME           worker name (default: host name)\n"
    "  --cache DIR           blobs, zone files and spool (default: ~/.cache/bakefarm-worker)\n"
    "  --threads N           bake threads (default: all cores)\n"
    "  --once                bake one job, then sign off and exit\n"
    "  --wait S              long-poll wait, 1..60 (default 30)\n"
    "  --grace S             SIGTERM grace period (default 25)\n"
    "  --scenes N            Embree scenes kept in memory (default 2)\n"
    "  --backoff-initial S   first retry delay when the server is unreachable (default 1)\n"
    "  --backoff-max S       longest retry delay (default 10); an answer to any call (a\n"
    "                        heartbeat) ends the wait early, a Retry-After from the server wins\n"
    "  --max-batch N         after a job that took under a second, lease up to N jobs at once\n"
    "                        (each its own lease; default 1 = one job a lease)\n"
    "exit codes: 0 stopped cleanly, 2 bad command line or worker token refused, 1 failure\n";

// The worker token from a file: the first line, without surrounding blanks. A file other users
// can read is used but named in a warning.
std::string read_token_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, "--token-file", std::string("cannot read: ") + std::strerror(errno));
  std::string token;
  std::getline(in, token);
  const auto b = token.find_first_not_of(" \t\r"), e = token.find_last_not_of(" \t\r");
  token = b == std::string::npos ? "" : token.substr(b, e - b + 1);
  if (token.empty()) throw InputError(path, "--token-file", "the first line holds no token");
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0 && (st.st_mode & 077))
    Log::warn("the token file is readable by other users; chmod 600 it", {{"path", path}});
  return token;
}

}  // namespace

int run_main(int argc, char** argv) {
  DaemonConfig c;
  if (const char* t = std::getenv("BAKEFARM_WORKER_TOKEN")) c.token = t;
  bool token_on_command_line = false;
  for (Flags flags(argc, argv, "run"); flags.next();) {
    const std::string& a = flags.flag();
    if (flags.help()) {
      std::cout << kRunUsage;
      return 0;
    } else if (a == "--server") c.server = flags.value();
    else if (a == "--token") {
      c.token = flags.secret();
      token_on_command_line = true;
    } else if (a == "--token-file") c.token = read_token_file(flags.value());
    else if (a == "--name") c.name = flags.value();
    else if (a == "--cache") c.cache_dir = flags.value();
    else if (a == "--threads") c.threads = static_cast<int>(flags.number(0, 4096));
    else if (a == "--once") c.once = true;
    else if (a == "--wait") c.wait_s = static_cast<int>(flags.number(1, 60));
    else if (a == "--grace") c.grace_s = flags.number(0, 86400);
    else if (a == "--scenes") c.scenes = static_cast<size_t>(flags.number(1, 64));
    else if (a == "--backoff-initial") c.backoff_initial_s = flags.number(0.001, 3600);
    else if (a == "--backoff-max") c.backoff_max_s = flags.number(0.001, 3600);
    else if (a == "--max-batch") c.max_batch = static_cast<int>(flags.number(1, 32));
    else flags.unknown();
  }
  if (c.server.empty()) throw InputError("command line", "--server", "missing (the scheduler's URL)");
  if (c.server.rfind("http://", 0) != 0 && c.server.rfind("https://", 0) != 0)
    throw InputError("command line", "--server", "must start with http:// or https://, got " + c.server);
  if (c.token.empty())
    throw InputError("command line", "--token-file",
                     "missing (the farm's worker token: --token-file PATH or BAKEFARM_WORKER_TOKEN)");
  if (token_on_command_line)
    Log::warn(
        "--token puts the worker token in the process list, where every user of this machine can read it; "
        "pass it in BAKEFARM_WORKER_TOKEN or --token-file instead");
  if (c.cache_dir.empty()) {
    const char* home = std::getenv("HOME");
    c.cache_dir = (fs::path(home ? home : "/tmp") / ".cache" / "bakefarm-worker").string();
  }
  c.cache_dir = fs::absolute(c.cache_dir).string();
  fs::create_directories(c.cache_dir);
  return run_daemon(c);
}

}  // namespace bakefarm
