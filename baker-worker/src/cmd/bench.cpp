// bench.cpp: `bakefarm-worker bench`: raw Embree throughput on the job's scene against the
// baker's effective ray rate on the same job, measured in one run.
#include "bake/bake.h"
#include "bake/job.h"
#include "bake/samplers.h"
#include "bake/scene.h"
#include "cmd/commands.h"
#include "util/check.h"
#include "util/flags.h"

#include <nlohmann/json.hpp>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <sys/resource.h>

#include <chrono>
#include <cstring>
#include <iostream>

namespace bakefarm {
namespace {

const char* kBenchUsage =
    "usage: bakefarm-worker bench --job JOB.json [--rays N] [--threads N]\n"
    "\n"
    "Traces N incoherent rays (random origins on the job's slice, uniform directions) with\n"
    "rtcIntersect1 and again with rtcOccluded1, then bakes the job. Prints one JSON object: the\n"
    "raw rates, the bake's rays per second, and their ratio, where the raw rate is weighted by\n"
    "the bake's own mix of closest-hit and shadow rays. Default N = 4,000,000.\n";

double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

struct RawRay {
  vec3 origin, direction;
};

// Rays per second of rtcIntersect1 (closest) or rtcOccluded1 (shadow) over `rays`.
double raw_rate(const Scene& scene, const std::vector<RawRay>& rays, bool closest) {
  auto start = std::chrono::steady_clock::now();
  std::atomic<uint64_t> hits{0};
  tbb::parallel_for(tbb::blocked_range<size_t>(0, rays.size(), 4096), [&](const tbb::blocked_range<size_t>& r) {
    uint64_t local = 0;
    for (size_t i = r.begin(); i != r.end(); ++i) {
      if (closest) local += scene.intersect(rays[i].origin, rays[i].direction).hit;
      else local += scene.occluded(rays[i].origin, rays[i].direction);
    }
    hits += local;
  });
  double s = seconds_since(start);
  CHECK(hits.load() <= rays.size());
  return rays.size() / s;
}

}  // namespace

int bench_main(int argc, char** argv) {
  std::string job_path;
  size_t ray_count = 4000000;
  int threads = 0;
  for (Flags flags(argc, argv, "bench"); flags.next();) {
    if (flags.help()) {
      std::cout << kBenchUsage;
      return 0;
    } else if (flags.is("--job")) job_path = flags.value();
    else if (flags.is("--rays")) ray_count = static_cast<size_t>(flags.count(1, 1ll << 32));
    else if (flags.is("--threads")) threads = static_cast<int>(flags.count(0, 4096));
    else flags.unknown();
  }
  Flags::require(job_path, "--job");
  ThreadSetup thread_setup(threads);
  Job job = load_job_file(job_path);
  Scene scene;
  auto load_start = std::chrono::steady_clock::now();
  for (const auto& g : job.zone.geometry) scene.load_file(g.path);
  scene.commit();
  double load_seconds = seconds_since(load_start);

  std::vector<RawRay> rays(ray_count);
  const float h = static_cast<float>(job.zone.levels[job.level]);
  for (size_t i = 0; i < ray_count; ++i) {
    Sample2 a = sample_2d(7, 0, static_cast<uint32_t>(i)), b = sample_2d(7, 1, static_cast<uint32_t>(i));
    rays[i].origin = vec3(static_cast<float>(job.zone.x0 + a.u0 * (job.zone.x1 - job.zone.x0)), h,
                          static_cast<float>(job.zone.z0 + a.u1 * (job.zone.z1 - job.zone.z0)));
    rays[i].direction = uniform_sphere(b.u0, b.u1);
  }
  raw_rate(scene, std::vector<RawRay>(rays.begin(), rays.begin() + std::min<size_t>(rays.size(), 100000)), true);
  double closest_rate = raw_rate(scene, rays, true);
  double shadow_rate = raw_rate(scene, rays, false);

  auto bake_start = std::chrono::steady_clock::now();
  TileResult tile = bake_tile(scene, job);
  double bake_seconds = seconds_since(bake_start);
  const double bake_rays = static_cast<double>(tile.intersect_rays + tile.occluded_rays);
  // The time raw Embree would need for the bake's own mix of rays.
  double raw_seconds = tile.intersect_rays / closest_rate + tile.occluded_rays / shadow_rate;

  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  nlohmann::json report = {
      {"job_id", job.job_id},
      {"triangles", scene.triangle_count()},
      {"scene_load_seconds", load_seconds},
      {"raw_intersect_rays_per_s", closest_rate},
      {"raw_occluded_rays_per_s", shadow_rate},
      {"bake_intersect_rays", tile.intersect_rays},
      {"bake_occluded_rays", tile.occluded_rays},
      {"bake_seconds", bake_seconds},
      {"bake_rays_per_s", bake_rays / bake_seconds},
      {"bake_texels_per_s", static_cast<double>(tile.width) * tile.height / bake_seconds},
      {"effective_ratio", raw_seconds / bake_seconds},
      {"peak_rss_mib", usage.ru_maxrss / 1024.0},
  };
  std::cout << report.dump(2) << std::endl;
  return 0;
}

}  // namespace bakefarm
