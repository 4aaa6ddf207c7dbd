// bake.cpp: the tile loop. A texel's samples depend only on (seed, product, level, texel,
// sample index), texels are independent and each sums its samples in order, so any tiling and
// any thread count give the same bits.
#include "bake/bake.h"

#include "bake/estimators.h"
#include "bake/integrators.h"
#include "bake/lights.h"
#include "util/check.h"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/global_control.h>
#include <tbb/parallel_for.h>
#include <tbb/task_scheduler_observer.h>

#include <pmmintrin.h>
#include <xmmintrin.h>

namespace bakefarm {
namespace {

void set_ftz_daz() {
  _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
  _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
}

class FtzObserver : public tbb::task_scheduler_observer {
 public:
  FtzObserver() { observe(true); }
  ~FtzObserver() override { observe(false); }
  void on_scheduler_entry(bool) override { set_ftz_daz(); }
};

void store(TileResult& out, size_t texel, const TexelStats& acc) {
  const int c = out.channels;
  out.valid[texel] = acc.taken ? static_cast<float>(acc.valid) / acc.taken : 0.0f;
  out.count[texel] = static_cast<float>(acc.valid);
  for (int k = 0; k < c; ++k) {
    out.value[texel * c + k] = static_cast<float>(acc.mean(k));
    out.variance[texel * c + k] = static_cast<float>(acc.variance(k));
    out.error[texel * c + k] = static_cast<float>(acc.standard_error(k));
  }
}

}  // namespace

struct ThreadSetup::Impl {
  std::unique_ptr<tbb::global_control> limit;
  FtzObserver observer;
};

ThreadSetup::ThreadSetup(int threads) : impl_(std::make_unique<Impl>()) {
  set_ftz_daz();
  if (threads > 0)
    impl_->limit = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                         static_cast<size_t>(threads));
}
ThreadSetup::~ThreadSetup() = default;

TileResult bake_tile(const Scene& scene, const Job& job, const RowCallback& on_row, const std::atomic<bool>* cancel) {
  return bake_tile_times(scene, job, on_row, cancel)[0];
}

std::vector<TileResult> bake_tile_times(const Scene& scene, const Job& job, const RowCallback& on_row,
                                        const std::atomic<bool>* cancel) {
  const ZoneSpec& zone = job.zone;
  const int size = zone.level_size(job.level);
  const double texel_w = (zone.x1 - zone.x0) / size, texel_d = (zone.z1 - zone.z0) / size;
  const float height = static_cast<float>(zone.levels[job.level]);

  // Irradiance and AO through the estimator the job's settings choose (estimators.h).
  std::unique_ptr<TexelEstimator> estimator;
  if (job.product != Product::kHeight) estimator = std::make_unique<TexelEstimator>(scene, job);
  const size_t times = estimator ? estimator->times() : 1;
  std::vector<TileResult> outs(times);
  for (TileResult& out : outs) {
    out.width = job.tile.width;
    out.height = job.tile.height;
    out.channels = job.product == Product::kIrradiance ? 3 : 1;
    const size_t texels = static_cast<size_t>(out.width) * out.height;
    out.value.assign(texels * out.channels, 0.0f);
    out.variance.assign(texels * out.channels, 0.0f);
    out.error.assign(texels * out.channels, 0.0f);
    out.valid.assign(texels, 0.0f);
    out.count.assign(texels, 0.0f);
  }
  TileResult& out = outs[0];
  const bool area = job.settings.area_average;
  HeightIntegrator height_rays(scene);

  std::atomic<int> rows_done{0};
  tbb::enumerable_thread_specific<Scene::RayCounts> rays;
  tbb::parallel_for(tbb::blocked_range<int>(0, out.height, 1), [&](const tbb::blocked_range<int>& rows) {
    set_ftz_daz();
    const Scene::RayCounts before = Scene::thread_rays();
    for (int row = rows.begin(); row != rows.end(); ++row) {
      if (cancel && cancel->load(std::memory_order_relaxed)) break;
      const int iy = job.tile.y + row;
      for (int col = 0; col < out.width; ++col) {
        const int ix = job.tile.x + col;
        const uint64_t key = texel_key(job.seed, job.product, job.level, ix, iy);
        const size_t texel = static_cast<size_t>(row) * out.width + col;
        if (!estimator) {
          // Highest hit over stratified down-rays: a shelter anywhere in the texel counts.
          TexelStats acc;
          float highest = HeightIntegrator::kNoGeometry;
          for (int s = 0; s < job.samples; ++s) {
            Sample2 u = sample_2d(key, 0, static_cast<uint32_t>(s));
            float x = static_cast<float>(zone.x0 + (ix + u.u0) * texel_w);
            float z = static_cast<float>(zone.z0 + (iy + u.u1) * texel_d);
            SampleValue v = height_rays.sample(x, z);
            acc.taken = s + 1;
            if (v.valid) {
              highest = std::fmax(highest, v.value.x);
              acc.add(0, v.value, v.value.x);
            }
          }
          store(out, texel, acc);
          out.value[texel] = highest;
          continue;
        }
        auto position = [&](Sample2 u) {
          float fx = area ? u.u0 : 0.5f, fz = area ? u.u1 : 0.5f;
          return vec3(static_cast<float>(zone.x0 + (ix + fx) * texel_w), height,
                      static_cast<float>(zone.z0 + (iy + fz) * texel_d));
        };
        const std::vector<TexelStats> acc = estimator->estimate_times(key, job.samples, position);
        for (size_t t = 0; t < times; ++t) store(outs[t], texel, acc[t]);
      }
      if (on_row) on_row(++rows_done);
    }
    const Scene::RayCounts& after = Scene::thread_rays();
    rays.local().intersect += after.intersect - before.intersect;
    rays.local().occluded += after.occluded - before.occluded;
  });
  for (TileResult& o : outs) {
    o.cancelled = cancel && cancel->load();
    for (const auto& r : rays) {
      o.intersect_rays += r.intersect;
      o.occluded_rays += r.occluded;
    }
  }
  return outs;
}

}  // namespace bakefarm
