// bake.cpp: `bakefarm-worker bake`: one job file, or a JSON-lines file of jobs, into result
// EXRs, with progress as JSON lines on stdout.
#include "bake/bake.h"
#include "bake/exr_io.h"
#include "bake/job.h"
#include "bake/scene.h"
#include "cmd/commands.h"
#include "util/check.h"
#include "util/flags.h"
#include "worker/scene_cache.h"

#include <nlohmann/json.hpp>

#include <atomic>
#include <cctype>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <thread>

namespace bakefarm {
namespace {

using nlohmann::json;

const char* kBakeUsage =
    "usage: bakefarm-worker bake --job JOB.json --out TILE.exr [--threads N]\n"
    "       bakefarm-worker bake --jobs JOBS.jsonl --out-dir DIR [--threads N]\n"
    "\n"
    "Bakes one job, or one job per line of a JSON-lines file (jobs of the same geometry share\n"
    "one Embree scene; results go to DIR/<job_id>.exr). Progress goes to stdout as JSON lines.\n"
    "  --threads N   worker threads (default: all cores)\n"
    "exit codes: 0 done, 2 bad input (one line on stderr names the file and field), 1 failure\n";

// Prints {"event":"progress"} lines at most every 200 ms from its own thread.
class ProgressReporter {
 public:
  ProgressReporter(std::string job_id, int total) : job_id_(std::move(job_id)), total_(total) {
    thread_ = std::thread([this] { run(); });
  }
  ~ProgressReporter() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    wake_.notify_all();
    thread_.join();
    print(done_.load());
  }
  void rows_done(int rows) {
    int prev = done_.load();
    while (rows > prev && !done_.compare_exchange_weak(prev, rows)) {}
  }

 private:
  void run() {
    std::unique_lock<std::mutex> lock(mutex_);
    int printed = -1;
    while (!wake_.wait_for(lock, std::chrono::milliseconds(200), [this] { return stop_; })) {
      int d = done_.load();
      if (d != printed) print(printed = d);
    }
  }
  void print(int done) {
    std::lock_guard<std::mutex> lock(print_mutex_);
    std::cout << json{{"event", "progress"}, {"job_id", job_id_}, {"done", done}, {"total", total_}}.dump()
              << std::endl;
  }
  std::string job_id_;
  int total_;
  std::atomic<int> done_{0};
  std::mutex mutex_, print_mutex_;
  std::condition_variable wake_;
  bool stop_ = false;
  std::thread thread_;
};

void run_job(SceneCache& cache, const Job& job, const std::string& out_path) {
  auto start = std::chrono::steady_clock::now();
  std::shared_ptr<const Scene> cached = cache.get(job);
  const Scene& scene = *cached;
  TileResult tile;
  {
    ProgressReporter progress(job.job_id, job.tile.height);
    tile = bake_tile(scene, job, [&](int rows) { progress.rows_done(rows); });
  }
  write_tile_exr(out_path, job, tile);
  double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << json{{"event", "done"},
                    {"job_id", job.job_id},
                    {"out", out_path},
                    {"seconds", seconds},
                    {"rays", tile.intersect_rays + tile.occluded_rays}}
                   .dump()
            << std::endl;
}

bool safe_file_name(const std::string& id) {
  if (id.empty() || id.size() > 200 || id == "." || id == "..") return false;
  for (char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_' || c == '.')) return false;
  return true;
}

}  // namespace

int bake_main(int argc, char** argv) {
  std::string job_path, jobs_path, out_path, out_dir;
  int threads = 0;
  for (Flags flags(argc, argv, "bake"); flags.next();) {
    if (flags.help()) {
      std::cout << kBakeUsage;
      return 0;
    } else if (flags.is("--job")) job_path = flags.value();
    else if (flags.is("--jobs")) jobs_path = flags.value();
    else if (flags.is("--out")) out_path = flags.value();
    else if (flags.is("--out-dir")) out_dir = flags.value();
    else if (flags.is("--threads")) threads = static_cast<int>(flags.count(0, 4096));
    else flags.unknown();
  }
  ThreadSetup thread_setup(threads);
  SceneCache cache;
  if (!job_path.empty()) {
    if (out_path.empty()) throw InputError("command line", "--out", "missing (where to write the result)");
    run_job(cache, load_job_file(job_path), out_path);
    return 0;
  }
  if (jobs_path.empty() || out_dir.empty()) {
    std::cerr << kBakeUsage;
    return 2;
  }
  std::ifstream in(jobs_path);
  if (!in) throw InputError(jobs_path, "", "cannot open the jobs file");
  std::filesystem::create_directories(out_dir);
  const std::string base = std::filesystem::path(jobs_path).parent_path().string();
  std::string line;
  for (int line_no = 1; std::getline(in, line); ++line_no) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string source = jobs_path + ":" + std::to_string(line_no);
    json doc;
    try {
      doc = json::parse(line);
    } catch (const json::parse_error& e) {
      throw InputError(source, "", std::string("not valid JSON: ") + e.what());
    }
    Job job = parse_job(doc, source, base);
    if (!safe_file_name(job.job_id))
      throw InputError(source, "job_id", "must be letters, digits, '-', '_' or '.' (it names a file)");
    run_job(cache, job, (std::filesystem::path(out_dir) / (job.job_id + ".exr")).string());
  }
  return 0;
}

}  // namespace bakefarm
