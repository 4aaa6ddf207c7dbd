// bake.cpp: the tile loop. A texel's samples depend only on (seed, product, level, texel,
// sample index), texels are independent and each sums its samples in order, so any tiling and
// any thread count give the same bits.
#include "bake.h"

#include "check.h"
#include "estimators.h"
#include "integrators.h"
#include "lights.h"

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

// Running mean and variance per texel, in double so the order-fixed sum is exact enough.
struct Accumulator {
  dvec3 sum{0}, sum_sq{0};
  int valid = 0;
  void add(const vec3& v) {
    dvec3 d(v);
    sum += d;
    sum_sq += d * d;
    ++valid;
  }
};

void store(TileResult& out, size_t texel, const Accumulator& acc, int samples) {
  const int c = out.channels;
  out.valid[texel] = static_cast<float>(acc.valid) / samples;
  out.count[texel] = static_cast<float>(acc.valid);
  for (int k = 0; k < c; ++k) {
    double mean = acc.valid ? acc.sum[k] / acc.valid : 0.0;
    double var = acc.valid > 1 ? std::max(0.0, (acc.sum_sq[k] - acc.valid * mean * mean) / (acc.valid - 1)) : 0.0;
    out.value[texel * c + k] = static_cast<float>(mean);
    out.variance[texel * c + k] = static_cast<float>(var);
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

TileResult bake_tile(const Scene& scene, const Job& job, const RowCallback& on_row,
                     const std::atomic<bool>* cancel) {
  // Adaptive sampling, the radiance cache and the other variants live in estimators.cpp.
  if (job.product != Product::kHeight && job.settings.extended()) {
    TileResult extended = bake_tile_extended(scene, job, on_row, cancel);
    extended.cancelled = cancel && cancel->load();
    return extended;
  }
  const ZoneSpec& zone = job.zone;
  const int size = zone.level_size(job.level);
  const double texel_w = (zone.x1 - zone.x0) / size, texel_d = (zone.z1 - zone.z0) / size;
  const float height = static_cast<float>(zone.levels[job.level]);

  TileResult out;
  out.width = job.tile.width;
  out.height = job.tile.height;
  out.channels = job.product == Product::kIrradiance ? 3 : 1;
  const size_t texels = static_cast<size_t>(out.width) * out.height;
  out.value.assign(texels * out.channels, 0.0f);
  out.variance.assign(texels * out.channels, 0.0f);
  out.valid.assign(texels, 0.0f);
  out.count.assign(texels, 0.0f);

  std::unique_ptr<Sky> sky;
  std::unique_ptr<IrradianceIntegrator> irradiance;
  if (job.product == Product::kIrradiance) {
    sky = std::make_unique<Sky>(job.lighting.sky);
    irradiance = std::make_unique<IrradianceIntegrator>(scene, job.lighting, *sky, job.settings);
  }
  AoIntegrator ao(scene, static_cast<float>(job.settings.ao_radius));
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
        Accumulator acc;
        if (job.product == Product::kHeight) {
          // Highest hit over stratified down-rays: a shelter anywhere in the texel counts.
          float highest = HeightIntegrator::kNoGeometry;
          for (int s = 0; s < job.samples; ++s) {
            Sample2 u = sample_2d(key, 0, static_cast<uint32_t>(s));
            float x = static_cast<float>(zone.x0 + (ix + u.u0) * texel_w);
            float z = static_cast<float>(zone.z0 + (iy + u.u1) * texel_d);
            SampleValue v = height_rays.sample(x, z);
            if (v.valid) {
              highest = std::fmax(highest, v.value.x);
              acc.add(v.value);
            }
          }
          store(out, texel, acc, job.samples);
          out.value[texel] = highest;
          continue;
        }
        for (int s = 0; s < job.samples; ++s) {
          SampleStream stream(key, static_cast<uint32_t>(s));
          Sample2 u = stream.next_2d();
          vec3 p(static_cast<float>(zone.x0 + (ix + u.u0) * texel_w), height,
                 static_cast<float>(zone.z0 + (iy + u.u1) * texel_d));
          SampleValue v = irradiance ? irradiance->sample(p, stream) : ao.sample(p, stream);
          if (v.valid) {
            CHECK(all_finite(v.value));
            acc.add(v.value);
          }
        }
        store(out, texel, acc, job.samples);
      }
      if (on_row) on_row(++rows_done);
    }
    const Scene::RayCounts& after = Scene::thread_rays();
    rays.local().intersect += after.intersect - before.intersect;
    rays.local().occluded += after.occluded - before.occluded;
  });
  out.cancelled = cancel && cancel->load();
  for (const auto& r : rays) {
    out.intersect_rays += r.intersect;
    out.occluded_rays += r.occluded;
  }
  return out;
}

}  // namespace bakefarm
