// bake.h: bake one job's tile, in parallel, deterministically.
#pragma once

#include "bake/job.h"
#include "bake/scene.h"

#include <atomic>
#include <functional>
#include <memory>
#include <vector>

namespace bakefarm {

// Per-texel results of one tile, row-major, row 0 at the smallest z.
struct TileResult {
  int width = 0, height = 0;
  int channels = 3;                                // 3 for irradiance, 1 for ao and height
  std::vector<float> value;                        // channels per texel: mean over valid samples (0 where none)
  std::vector<float> variance;                     // channels per texel: sample variance of valid samples
  std::vector<float> error;                        // channels per texel: standard error of the mean (adaptive.h)
  std::vector<float> valid;                        // fraction of samples that were valid
  std::vector<float> count;                        // number of valid samples
  uint64_t intersect_rays = 0, occluded_rays = 0;  // rays traced
  bool cancelled = false;                          // `cancel` was set: rows are missing, do not use the result
};

// Rows finished so far, for progress reports from another thread.
using RowCallback = std::function<void(int rows_done)>;

// Setting `*cancel` (from any thread) stops the bake at the next row; the result is then
// marked `cancelled`. It never changes the bits of a bake that runs to the end.
TileResult bake_tile(const Scene& scene, const Job& job, const RowCallback& on_row = {},
                     const std::atomic<bool>* cancel = nullptr);
// Every time of day of the job (job.times; one entry for a job without), in one pass whose
// paths are shared by the times (integrators.h): entry t has the bytes bake_tile gives
// time_job(job, t). The ray counts of each entry are those of the whole pass.
std::vector<TileResult> bake_tile_times(const Scene& scene, const Job& job, const RowCallback& on_row = {},
                                        const std::atomic<bool>* cancel = nullptr);

// Sets flush-to-zero / denormals-are-zero on every TBB worker (Embree wants it, and it keeps
// float results identical across threads) and optionally limits the thread count.
class ThreadSetup {
 public:
  explicit ThreadSetup(int threads);  // 0 = all cores
  ~ThreadSetup();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace bakefarm
