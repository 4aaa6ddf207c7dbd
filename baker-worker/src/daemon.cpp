// daemon.cpp: register, lease, download, bake, spool, upload, loop (docs/protocol.md).
//
// Threads: the main thread runs the loop and the bake (TBB workers under it); a heartbeat
// thread per job keeps the lease, reports progress, and turns "abort", 409 or a SIGTERM that
// the job would not survive into the bake's cancel flag. Each thread has its own HTTP client.
#include "flags.h"
#include "daemon.h"

#include "bake.h"
#include "blob_cache.h"
#include "check.h"
#include "exr_io.h"
#include "job.h"
#include "log.h"
#include "protocol.h"
#include "scene_cache.h"
#include "sha256.h"
#include "spool.h"

#include <OpenImageIO/imageio.h>
#include <sys/stat.h>
#include <tbb/info.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <csignal>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <optional>
#include <thread>

namespace bakefarm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

// Signals counted, and when the first came (CLOCK_MONOTONIC ns; clock_gettime is
// async-signal-safe). A signal within 1 s of the first is the same request: a terminal's Ctrl-C
// reaches `bakefarm worker` and its children at once, and it forwards one more.
std::atomic<int> g_signals{0};
std::atomic<long long> g_first_signal_ns{0};
extern "C" void on_signal(int) {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  const long long now = ts.tv_sec * 1000000000LL + ts.tv_nsec;
  long long first = 0;
  if (g_first_signal_ns.compare_exchange_strong(first, now)) {
    g_signals.store(1);
  } else if (now - first > 1000000000LL) {
    g_signals.fetch_add(1);
  }
}

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// SIGTERM/SIGINT: the first asks for a graceful stop, the second for an immediate one.
class Shutdown {
 public:
  bool requested() {
    if (g_signals.load() == 0) return false;
    std::lock_guard<std::mutex> lock(mutex_);
    if (!since_) {
      since_ = Clock::now();
      Log::info("shutdown requested", {{"signals", g_signals.load()}});
    }
    return true;
  }
  bool immediate() { return requested() && g_signals.load() > 1; }
  // Seconds left of the grace period (infinite before any signal).
  double grace_left(double grace_s) {
    if (!requested()) return INFINITY;
    std::lock_guard<std::mutex> lock(mutex_);
    return grace_s - seconds_since(*since_);
  }

 private:
  std::mutex mutex_;
  std::optional<Clock::time_point> since_;
};

enum class StopReason { kNone = 0, kAbort, kLost, kShutdown };

const char* reason_name(StopReason r) {
  switch (r) {
    case StopReason::kAbort: return "server asked to abort";
    case StopReason::kLost: return "lease lost (409)";
    case StopReason::kShutdown: return "shutdown: the job would not end within the grace period";
    default: return "none";
  }
}

// The shared state of one job between the main thread and its heartbeat thread.
struct JobState {
  std::atomic<bool> cancel{false};
  std::atomic<int> reason{0};
  std::atomic<long> done{0}, total{0};
  enum Phase { kPreparing, kBaking, kFinishing };
  std::atomic<int> phase{kPreparing};  // downloads and scene / the bake / spool and upload
  Clock::time_point bake_start = Clock::now();
  std::mutex mutex;
  void stop(StopReason r) {
    int expected = 0;
    reason.compare_exchange_strong(expected, static_cast<int>(r));
    cancel = true;
  }
  StopReason why() const { return static_cast<StopReason>(reason.load()); }
  // The server said the lease is no longer ours (409, 403/404) or asked to abort: nothing of
  // this job can be recorded any more.
  bool lease_gone() const { return why() == StopReason::kLost || why() == StopReason::kAbort; }
};

class Heartbeat {
 public:
  Heartbeat(const DaemonConfig& config, const ProtocolClient& main, double interval_s, std::string lease_id,
            JobState& state, Shutdown& shutdown, ServerContact& contact)
      : config_(config), interval_s_(interval_s), lease_id_(std::move(lease_id)), state_(state), shutdown_(shutdown),
        contact_(contact),
        client_(config.server, HttpClient::Options{5, std::max(5.0, interval_s * 2), [this] { return stopping(); }}) {
    client_.set_session(main.worker_id(), main.session_token());
    thread_ = std::thread([this] { run(); });
  }
  ~Heartbeat() { stop(); }
  void stop() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

 private:
  bool stopping() {
    std::lock_guard<std::mutex> lock(mutex_);
    return stop_;
  }
  void run() {
    auto next = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(interval_s_));
    std::unique_lock<std::mutex> lock(mutex_);
    while (!stop_) {
      wake_.wait_for(lock, std::chrono::milliseconds(50), [this] { return stop_; });
      if (stop_) break;
      lock.unlock();
      check_shutdown();
      if (Clock::now() >= next && !state_.lease_gone()) {  // a lost lease is not beaten back to life
        beat();
        next = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(interval_s_));
      }
      lock.lock();
    }
  }
  // On SIGTERM: keep baking only if the progress so far says the job ends within the grace
  // period (with room for the upload); a second signal stops at once.
  void check_shutdown() {
    if (state_.cancel || !shutdown_.requested() || state_.phase == JobState::kFinishing) return;
    if (state_.phase == JobState::kPreparing) {  // nothing baked yet: hand the job back now
      Log::info("stopping the job for shutdown before its bake");
      state_.stop(StopReason::kShutdown);
      return;
    }
    const double left = shutdown_.grace_left(config_.grace_s) - 2.0;  // room for spool + upload
    const long done = state_.done, total = state_.total;
    const double elapsed = seconds_since(state_.bake_start);
    bool give_up = shutdown_.immediate() || left <= 0;
    if (!give_up && total > 0) {
      if (done > 0) give_up = elapsed / done * (total - done) > left;
      else give_up = elapsed > std::min(2.0, left);  // no progress yet: no estimate
    }
    if (give_up) {
      Log::info("stopping the bake for shutdown", {{"done", done}, {"total", total}, {"grace_left_s", left}});
      state_.stop(StopReason::kShutdown);
    }
  }
  // Any answer also tells contact_ (after acting on it: a retry it wakes sees the lease's fate).
  void beat() {
    try {
      std::string expiry;
      HeartbeatAction a = client_.heartbeat(lease_id_, state_.done, state_.total, &expiry);
      if (a == HeartbeatAction::kAbort) {
        Log::warn("heartbeat: server asked to abort");
        state_.stop(StopReason::kAbort);
      } else if (a == HeartbeatAction::kLost) {
        Log::warn("heartbeat: lease lost (409)");
        state_.stop(StopReason::kLost);
      }
      contact_.answered();
    } catch (const TransportError& e) {
      if (!e.aborted()) Log::warn("heartbeat: no answer", {{"error", e.what()}});
    } catch (const ProtocolError& e) {
      if (e.status() == 403 || e.status() == 404) {  // not (or no longer) a lease of ours: it cannot come back
        Log::warn("heartbeat: the server does not know this lease as ours; dropping the job", {{"error", e.what()}});
        state_.stop(StopReason::kLost);
      } else {
        Log::warn("heartbeat: unexpected answer", {{"error", e.what()}});
      }
      contact_.answered();
    } catch (const std::exception& e) {
      Log::warn("heartbeat: unexpected answer", {{"error", e.what()}});
    }
  }

  const DaemonConfig& config_;
  double interval_s_;
  std::string lease_id_;
  JobState& state_;
  Shutdown& shutdown_;
  ServerContact& contact_;
  ProtocolClient client_;
  std::mutex mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  std::thread thread_;
};

class FatalError : public std::runtime_error {
 public:
  FatalError(const std::string& what, int code) : std::runtime_error(what), code_(code) {}
  int code() const { return code_; }

 private:
  int code_;
};

class Daemon {
 public:
  explicit Daemon(DaemonConfig config)
      : config_(std::move(config)),
        client_(config_.server, HttpClient::Options{5, 60, {}, "bakefarm-worker", &contact_}),
        blobs_(config_.cache_dir),
        spool_((fs::path(config_.cache_dir) / "spool").string()),
        scenes_(config_.scenes),
        backoff_(config_.backoff_initial_s, config_.backoff_max_s) {}

  int run() {
    const int threads = config_.threads > 0 ? config_.threads : tbb::info::default_concurrency();
    ThreadSetup thread_setup(config_.threads);
    Log::info("starting", {{"server", config_.server}, {"cache", config_.cache_dir}, {"threads", threads},
                           {"version", BAKEFARM_VERSION}});
    try {
      client_.http().set_abort([this] { return shutdown_.requested(); });
      register_worker(threads);
      flush_spool();
      while (!shutdown_.requested()) {
        std::optional<Lease> lease = lease_next(threads);
        if (!lease) continue;
        process(*lease);
        if (config_.once) break;
      }
    } catch (const Stopped&) {
      // a shutdown interrupted a wait; fall through to sign-off
    } catch (const FatalError& e) {
      Log::error(e.what());
      return e.code();
    }
    sign_off();
    Log::info("stopped");
    return 0;
  }

 private:
  std::function<bool()> on_shutdown() {
    return [this] { return shutdown_.requested(); };
  }
  std::function<void(const RetryReason&)> retry_log(const std::string& call) {
    return [call](const RetryReason& why) {
      if (why.status == 0) {
        Log::warn("server unreachable, retrying", {{"call", call}, {"error", why.message}, {"retry_in_s", why.delay_s}});
      } else {  // the server answered: say what it said (a full store, an overloaded proxy, ...)
        Log::warn(why.server_delay ? "server busy, retrying when it asked" : "server error, retrying",
                  {{"call", call}, {"status", why.status}, {"error", why.message}, {"retry_in_s", why.delay_s}});
      }
    };
  }

  void register_worker(int threads) {
    char host[256] = {0};
    ::gethostname(host, sizeof host - 1);
    const std::string name = config_.name.empty() ? host : config_.name;
    try {
      reg_ = retry_protocol([&] { return client_.register_worker(config_.token, name, host, BAKEFARM_VERSION, threads); },
                            backoff_, on_shutdown(), retry_log("register"), &contact_);
    } catch (const ProtocolError& e) {
      if (e.status() == 401 || e.status() == 403)
        throw FatalError(std::string("the server refused the worker token: ") + e.what(), 2);
      throw FatalError(e.what(), 1);
    }
    registered_ = true;
    Log::set_context("worker_id", reg_.worker_id);
    Log::info("registered", {{"name", name}, {"heartbeat_interval_s", reg_.heartbeat_interval_s},
                             {"lease_seconds", reg_.lease_seconds}});
  }

  std::optional<Lease> lease_next(int threads) {
    try {
      return retry_protocol([&] { return client_.lease(config_.wait_s); }, backoff_, on_shutdown(), retry_log("lease"),
                            &contact_);
    } catch (const ProtocolError& e) {
      if (e.status() == 401 || e.status() == 403 || e.status() == 404) {
        // The server no longer knows this session (its state was reset): register again.
        Log::warn("session rejected, registering again", {{"error", e.what()}});
        register_worker(threads);
        return std::nullopt;
      }
      Log::error("lease: unexpected answer", {{"error", e.what()}});
      sleep_unless(backoff_.next(), on_shutdown());
      return std::nullopt;
    }
  }

  void process(const Lease& lease) {
    std::string job_id = lease.job.value("job_id", std::string());
    Log::set_context("lease_id", lease.lease_id);
    Log::set_context("job_id", job_id);
    Log::info("leased", {{"lease_expiry", lease.lease_expiry}});
    JobState state;
    try {
      state.total = lease.job.at("tile").at("height").get<long>();
    } catch (const std::exception&) {
    }
    Heartbeat heartbeat(config_, client_, reg_.heartbeat_interval_s, lease.lease_id, state, shutdown_, contact_);
    // While this job runs, a transfer stops when the job is cancelled or on a second signal.
    client_.http().set_abort([&] { return state.cancel.load() || shutdown_.immediate(); });
    auto job_stopped = [&] { return state.cancel.load() || shutdown_.immediate(); };

    std::string failure;
    bool bad_input = false;
    try {
      const auto start = Clock::now();
      json doc = retry_protocol(
          [&] {
            return blobs_.materialize(lease.job, [&](const std::string& sha, const std::function<void(const char*, size_t)>& sink) {
              Log::info("downloading blob", {{"sha256", sha}});
              return client_.get_blob(sha, sink);
            });
          },
          backoff_, job_stopped, retry_log("blob"), &contact_);
      Job job = parse_job(doc, "lease " + lease.lease_id, "");
      state.total = job.tile.height;
      const size_t loads = scenes_.loads();
      std::shared_ptr<const Scene> scene = scenes_.get(job);
      Log::info(scenes_.loads() > loads ? "scene loaded" : "scene reused",
                {{"triangles", scene->triangle_count()}, {"seconds", seconds_since(start)}});
      state.bake_start = Clock::now();
      state.phase = JobState::kBaking;
      TileResult tile = bake_tile(*scene, job, [&](int rows) {
        long prev = state.done;
        while (rows > prev && !state.done.compare_exchange_weak(prev, rows)) {}
      }, &state.cancel);
      if (tile.cancelled) throw Stopped();
      state.phase = JobState::kFinishing;
      const double bake_s = seconds_since(state.bake_start);
      write_tile_exr(spool_.result_path(lease.lease_id), job, tile);
      SpoolRecord record;
      record.lease_id = lease.lease_id;
      record.job_id = job.job_id;
      record.worker_id = client_.worker_id();
      record.session_token = client_.session_token();
      SpoolEntry entry = spool_.put(record);
      Log::info("baked", {{"seconds", bake_s}, {"rays", tile.intersect_rays + tile.occluded_rays},
                          {"sha256", entry.record().sha256}, {"bytes", entry.record().size}});
      // The heartbeat goes on during the upload, so a slow upload keeps its lease, and it ends
      // the upload (and its back-off) the moment the server says the lease is gone.
      client_.http().set_abort([&] { return upload_stop() || state.lease_gone(); });
      upload(entry, &state);
    } catch (const Stopped&) {
      if (state.why() != StopReason::kNone) Log::warn("job stopped", {{"reason", reason_name(state.why())}});
      else Log::warn("job interrupted");
    } catch (const InputError& e) {
      failure = e.what();
      bad_input = true;
    } catch (const std::exception& e) {
      failure = e.what();
    }
    heartbeat.stop();
    client_.http().set_abort([this] { return shutdown_.requested(); });
    if (!failure.empty() && !state.cancel) report_failure(lease.lease_id, failure, bad_input);
    Log::clear_context("lease_id");
    Log::clear_context("job_id");
  }

  // After a SIGTERM the upload may take what is left of the grace period; the result stays
  // spooled (and goes up after the restart) if the server does not answer by then.
  bool upload_stop() { return shutdown_.immediate() || shutdown_.grace_left(config_.grace_s) <= 0; }

  // Uploads one spooled entry; deletes it after 2xx or 409, moves it aside after 422 (or when
  // no session is accepted for it). Throws Stopped when the upload must wait for a restart.
  // When the job's heartbeat hears the lease is gone (`job` given) the upload and its back-off
  // end at once. After "abort" the entry is deleted. After 409 one more try goes at once: the
  // server records a late result while nobody else has the job (else 409; 200 if it already has
  // these bytes); whatever it answers, or if it does not, the entry is then deleted, since no
  // later try can do better and waiting would only delay the next lease.
  void upload(SpoolEntry& entry, const JobState* job = nullptr) {
    const SpoolRecord& rec = entry.record();
    std::function<bool()> lease_gone;
    if (job) lease_gone = [job] { return job->lease_gone(); };
    std::pair<UploadOutcome, std::string> result;
    try {
      result = send(rec, entry.read_bytes(), lease_gone);
    } catch (const Stopped&) {
      if (job && job->lease_gone()) {
        std::string outcome = "not tried (aborted)";
        if (job->why() == StopReason::kLost) outcome = last_try(rec, entry.read_bytes());
        spool_.remove(entry);
        Log::warn("upload dropped: the server no longer holds this lease for us; back to leasing",
                  {{"lease_id", rec.lease_id}, {"sha256", rec.sha256}, {"reason", reason_name(job->why())},
                   {"last_try", outcome}});
        return;
      }
      Log::warn("shutdown before the upload was answered: the result stays spooled for the next start",
                {{"lease_id", rec.lease_id}, {"sha256", rec.sha256}});
      left_spooled_ = true;
      throw;
    } catch (const ProtocolError& e) {
      Log::error("upload refused; result kept in spool/rejected", {{"error", e.what()}, {"sha256", rec.sha256}});
      spool_.reject(entry, e.what());
      return;
    }
    const json fields = {{"lease_id", rec.lease_id}, {"job_id", rec.job_id}, {"sha256", rec.sha256},
                         {"outcome", upload_outcome_name(result.first)}};
    switch (result.first) {
      case UploadOutcome::kRecorded:
      case UploadOutcome::kAlreadyRecorded:
        spool_.remove(entry);
        Log::info("uploaded", fields);
        break;
      case UploadOutcome::kLost:
        spool_.remove(entry);
        Log::warn("upload: lease lost and a different result is recorded; dropped", fields);
        break;
      case UploadOutcome::kRejected:
        spool_.reject(entry, "422: " + result.second);
        Log::error("upload rejected as not a valid result (kept in spool/rejected)",
                   {{"lease_id", rec.lease_id}, {"job_id", rec.job_id}, {"answer", result.second}});
        break;
    }
  }

  // One upload of a result whose lease was lost, no retry: what came of it, for the log.
  std::string last_try(const SpoolRecord& rec, const std::string& bytes) {
    client_.http().set_abort([this] { return upload_stop(); });
    try {
      std::string message;
      UploadOutcome o = client_.upload_result(rec.lease_id, bytes, rec.sha256, &message);
      if (o == UploadOutcome::kRecorded || o == UploadOutcome::kAlreadyRecorded)
        Log::info("uploaded", {{"lease_id", rec.lease_id}, {"job_id", rec.job_id}, {"sha256", rec.sha256},
                               {"outcome", upload_outcome_name(o)}, {"late", true}});
      return upload_outcome_name(o);
    } catch (const std::exception& e) {
      return e.what();
    }
  }

  // PUTs the result with the session that holds its lease, retrying while there is no answer.
  std::pair<UploadOutcome, std::string> send(const SpoolRecord& rec, const std::string& bytes,
                                             const std::function<bool()>& lease_gone) {
    auto stop = [&] { return upload_stop() || (lease_gone && lease_gone()); };
    auto attempt = [&](ProtocolClient& c) {
      std::string message;
      UploadOutcome outcome = retry_protocol([&] { return c.upload_result(rec.lease_id, bytes, rec.sha256, &message); },
                                             backoff_, stop, retry_log("upload"), &contact_);
      return std::make_pair(outcome, message);
    };
    if (rec.worker_id.empty() || rec.session_token == client_.session_token()) return attempt(client_);
    // A result spooled by an earlier run: its lease belongs to that run's session.
    ProtocolClient old(config_.server, HttpClient::Options{5, 60, stop, "bakefarm-worker", &contact_});
    old.set_session(rec.worker_id, rec.session_token);
    try {
      return attempt(old);
    } catch (const ProtocolError& e) {
      if (e.status() != 401 && e.status() != 403 && e.status() != 404) throw;
      Log::warn("the earlier session was rejected, uploading with this one", {{"error", e.what()}});
      return attempt(client_);
    }
  }

  // Spooled results of this or an earlier run go up before any new lease.
  void flush_spool() {
    std::vector<SpoolEntry> entries = spool_.pending();
    if (entries.empty()) return;
    Log::info("uploading spooled results", {{"count", entries.size()}});
    client_.http().set_abort([this] { return upload_stop(); });
    for (auto& entry : entries) upload(entry);
    client_.http().set_abort([this] { return shutdown_.requested(); });
  }

  void report_failure(const std::string& lease_id, const std::string& message, bool bad_input) {
    Log::error("job failed", {{"error", message}, {"bad_input", bad_input}});
    try {
      bool held = retry_protocol([&] { return client_.report_failure(lease_id, message, bad_input); }, backoff_,
                                 [this] { return shutdown_.immediate() || shutdown_.grace_left(config_.grace_s) <= 0; },
                                 retry_log("failure"), &contact_);
      if (!held) Log::warn("failure not recorded: lease already lost (409)");
    } catch (const Stopped&) {
      Log::warn("failure not reported before shutdown; the lease will expire");
    } catch (const std::exception& e) {
      Log::error("failure report refused", {{"error", e.what()}});
    }
  }

  void sign_off() {
    if (!registered_) return;
    if (left_spooled_) {
      // Signing off would end the session the spooled result's lease belongs to: keep it, so
      // the result can still go up after a restart (the lease expires on its own otherwise).
      Log::warn("not signing off: a finished result is still spooled for the next start");
      return;
    }
    try {
      ProtocolClient c(config_.server, HttpClient::Options{3, 5, {}});
      c.set_session(client_.worker_id(), client_.session_token());
      c.sign_off();
      Log::info("signed off");
    } catch (const std::exception& e) {
      Log::warn("sign-off failed; leases will expire", {{"error", e.what()}});
    }
  }

  DaemonConfig config_;
  ServerContact contact_;  // every client's answers: a sleeping retry wakes when the server is back
  ProtocolClient client_;
  BlobCache blobs_;
  Spool spool_;
  SceneCache scenes_;
  Backoff backoff_;
  Shutdown shutdown_;
  Registration reg_;
  bool registered_ = false;
  bool left_spooled_ = false;  // a result of this run is still in the spool
};

const char* kRunUsage =
    "usage: bakefarm-worker run --server URL [--token-file PATH] [--name NAME] [--cache DIR] [--threads N]\n"
    "                           [--once] [--wait S] [--grace S] [--scenes N]\n"
    "                           [--backoff-initial S] [--backoff-max S]\n"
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
    "exit codes: 0 stopped cleanly, 2 bad command line or worker token refused, 1 failure\n";


}  // namespace

int run_daemon(const DaemonConfig& config) {
  struct sigaction sa {};
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
  OIIO::attribute("debug", 0);  // stderr carries JSON lines only
  Daemon daemon(config);
  return daemon.run();
}

namespace {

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
    else flags.unknown();
  }
  if (c.server.empty()) throw InputError("command line", "--server", "missing (the scheduler's URL)");
  if (c.server.rfind("http://", 0) != 0 && c.server.rfind("https://", 0) != 0)
    throw InputError("command line", "--server", "must start with http:// or https://, got " + c.server);
  if (c.token.empty())
    throw InputError("command line", "--token-file", "missing (the farm's worker token: --token-file PATH or BAKEFARM_WORKER_TOKEN)");
  if (token_on_command_line)
    Log::warn("--token puts the worker token in the process list, where every user of this machine can read it; "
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
