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
    "one Embree scene; results go to DIR/<job_id>.exr; a job with \"times\" bakes its times of day\n"
    "in one pass, into DIR/<times[i].job_id>.exr). Progress goes to stdout as JSON lines.\n"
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

// A job with several times of day (job.times) is one pass whose tiles go to `out_paths[t]`,
// one "done" line each (their seconds and rays are the whole pass's, with "times": how many
// shared it); progress lines name every time's job id.
void run_job(SceneCache& cache, const Job& job, const std::vector<std::string>& out_paths) {
  auto start = std::chrono::steady_clock::now();
  std::shared_ptr<const Scene> cached = cache.get(job);
  const Scene& scene = *cached;
  std::vector<std::string> ids;
  if (job.times.empty()) ids.push_back(job.job_id);
  for (const TimeOfDay& t : job.times) ids.push_back(t.job_id);
  std::vector<TileResult> tiles;
  {
    std::vector<std::unique_ptr<ProgressReporter>> progress;
    for (const std::string& id : ids) progress.push_back(std::make_unique<ProgressReporter>(id, job.tile.height));
    tiles = bake_tile_times(scene, job, [&](int rows) {
      for (auto& p : progress) p->rows_done(rows);
    });
  }
  CHECK(tiles.size() == ids.size() && out_paths.size() == ids.size());
  for (size_t t = 0; t < tiles.size(); ++t) write_tile_exr(out_paths[t], time_job(job, t), tiles[t]);
  double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  for (size_t t = 0; t < tiles.size(); ++t) {
    json done{{"event", "done"},
              {"job_id", ids[t]},
              {"out", out_paths[t]},
              {"seconds", seconds},
              {"rays", tiles[t].intersect_rays + tiles[t].occluded_rays}};
    if (!job.times.empty()) done["times"] = ids.size();
    std::cout << done.dump() << std::endl;
  }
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
    Job job = load_job_file(job_path);
    if (!job.times.empty())
      throw InputError(job_path, "times", "a job with times of day writes one tile each: use --jobs and --out-dir");
    run_job(cache, job, {out_path});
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
    std::vector<std::string> outs;
    if (job.times.empty()) outs.push_back((std::filesystem::path(out_dir) / (job.job_id + ".exr")).string());
    for (size_t t = 0; t < job.times.size(); ++t) {
      if (!safe_file_name(job.times[t].job_id))
        throw InputError(source, "times[" + std::to_string(t) + "].job_id",
                         "must be letters, digits, '-', '_' or '.' (it names a file)");
      outs.push_back((std::filesystem::path(out_dir) / (job.times[t].job_id + ".exr")).string());
    }
    run_job(cache, job, outs);
  }
  return 0;
}

}  // namespace bakefarm
