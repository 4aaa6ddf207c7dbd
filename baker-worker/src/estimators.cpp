// estimators.cpp: per-texel sample loops for the extended estimators.
#include "estimators.h"

#include "adaptive.h"
#include "check.h"
#include "integrators.h"
#include "lights.h"
#include "radiance_cache.h"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <pmmintrin.h>
#include <xmmintrin.h>

#include <functional>
#include <memory>

namespace bakefarm {
namespace {

void set_ftz_daz() {
  _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
  _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
}

struct Accumulator {
  dvec3 sum{0}, sum_sq{0};
  double lum = 0, lum_sq = 0;  // of the adaptive rule's channel
  int valid = 0, taken = 0;
  void add(const vec3& v, double l) {
    dvec3 d(v);
    sum += d;
    sum_sq += d * d;
    lum += l;
    lum_sq += l * l;
    ++valid;
  }
};

// One job's estimator: the integrator, the sky and (for "cache") the shared radiance cache.
class TexelSampler {
 public:
  TexelSampler(const Scene& scene, const Job& job)
      : scene_(scene), job_(job), ao_(scene, static_cast<float>(job.settings.ao_radius)) {
    if (job.product == Product::kIrradiance) {
      sky_ = std::make_unique<Sky>(job.lighting.sky);
      path_ = std::make_unique<IrradianceIntegrator>(scene, job.lighting, *sky_, job.settings);
      if (job.settings.estimator == Estimator::kCache)
        cache_ = shared_radiance_cache(scene, job);
    }
  }

  SampleValue sample(const vec3& p, SampleStream& stream) const {
    if (!path_) return ao_.sample(p, stream);
    if (!cache_) return path_->sample(p, stream);
    // Two-pass: one ray, then the cached outgoing radiance of what it hits.
    Sample2 u = stream.next_2d();
    vec3 w = uniform_sphere(u.u0, u.u1);
    SurfaceHit first = scene_.intersect(p, w);
    SampleValue out;
    if (starts_inside(scene_, p, w, first)) return out;
    out.valid = true;
    vec3 L = !first.hit ? sky_->radiance(w) : first.back_face ? vec3(0) : cache_->lookup(first);
    out.value = kPi * L;
    if (job_.settings.include_direct) out.value += path_->direct_at_point(p, stream);
    return out;
  }

  // All samples of one texel or point: `position(u)` maps the first sample pair to a point.
  Accumulator estimate(uint64_t key, int samples, const std::function<vec3(Sample2)>& position) const {
    const BakeSettings& s = job_.settings;
    AdaptiveRule rule(samples, s.target_rel_error, s.min_samples);
    const bool random = s.sampler == SamplerKind::kRandom;
    Accumulator acc;
    for (int i = 0; i < samples; ++i) {
      SampleStream stream(key, static_cast<uint32_t>(i), random);
      vec3 p = position(stream.next_2d());
      SampleValue v = sample(p, stream);
      acc.taken = i + 1;
      if (v.valid) {
        CHECK(all_finite(v.value));
        acc.add(v.value, path_ ? luminance(v.value) : v.value.x);
      }
      if (rule.stop(acc.taken, acc.valid, acc.lum, acc.lum_sq)) break;
    }
    return acc;
  }

 private:
  const Scene& scene_;
  const Job& job_;
  AoIntegrator ao_;
  std::unique_ptr<Sky> sky_;
  std::unique_ptr<IrradianceIntegrator> path_;
  std::shared_ptr<const RadianceCache> cache_;
};

}  // namespace

TileResult bake_tile_extended(const Scene& scene, const Job& job, const RowCallback& on_row,
                              const std::atomic<bool>* cancel) {
  CHECK(job.product != Product::kHeight);
  const ZoneSpec& zone = job.zone;
  const int size = zone.level_size(job.level);
  const double texel_w = (zone.x1 - zone.x0) / size, texel_d = (zone.z1 - zone.z0) / size;
  const float height = static_cast<float>(zone.levels[job.level]);
  const bool area = job.settings.area_average;

  TileResult out;
  out.width = job.tile.width;
  out.height = job.tile.height;
  out.channels = job.product == Product::kIrradiance ? 3 : 1;
  const size_t texels = static_cast<size_t>(out.width) * out.height;
  out.value.assign(texels * out.channels, 0.0f);
  out.variance.assign(texels * out.channels, 0.0f);
  out.valid.assign(texels, 0.0f);
  out.count.assign(texels, 0.0f);

  set_ftz_daz();
  TexelSampler estimator(scene, job);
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
        auto position = [&](Sample2 u) {
          float fx = area ? u.u0 : 0.5f, fz = area ? u.u1 : 0.5f;
          return vec3(static_cast<float>(zone.x0 + (ix + fx) * texel_w), height,
                      static_cast<float>(zone.z0 + (iy + fz) * texel_d));
        };
        Accumulator acc = estimator.estimate(key, job.samples, position);
        const size_t texel = static_cast<size_t>(row) * out.width + col;
        out.valid[texel] = static_cast<float>(acc.valid) / acc.taken;
        out.count[texel] = static_cast<float>(acc.valid);
        for (int k = 0; k < out.channels; ++k) {
          double mean = acc.valid ? acc.sum[k] / acc.valid : 0.0;
          double var = acc.valid > 1 ? std::max(0.0, (acc.sum_sq[k] - acc.valid * mean * mean) / (acc.valid - 1)) : 0.0;
          out.value[texel * out.channels + k] = static_cast<float>(mean);
          out.variance[texel * out.channels + k] = static_cast<float>(var);
        }
      }
      if (on_row) on_row(++rows_done);
    }
    const Scene::RayCounts& after = Scene::thread_rays();
    rays.local().intersect += after.intersect - before.intersect;
    rays.local().occluded += after.occluded - before.occluded;
  });
  for (const auto& r : rays) {
    out.intersect_rays += r.intersect;
    out.occluded_rays += r.occluded;
  }
  return out;
}

std::vector<PointEstimate> estimate_points(const Scene& scene, const Job& job,
                                           const std::vector<vec3>& points, int samples) {
  CHECK(job.product != Product::kHeight);
  set_ftz_daz();
  TexelSampler estimator(scene, job);
  std::vector<PointEstimate> out(points.size());
  tbb::parallel_for(tbb::blocked_range<size_t>(0, points.size(), 1), [&](const tbb::blocked_range<size_t>& r) {
    set_ftz_daz();
    for (size_t i = r.begin(); i != r.end(); ++i) {
      // Points have their own streams: "level" -1 never names a texel.
      const uint64_t key = texel_key(job.seed, job.product, -1, static_cast<int>(i), 0);
      const vec3 p = points[i];
      Accumulator acc = estimator.estimate(key, samples, [&](Sample2) { return p; });
      PointEstimate& e = out[i];
      e.valid = acc.valid;
      e.taken = acc.taken;
      for (int k = 0; k < 3; ++k) {
        double mean = acc.valid ? acc.sum[k] / acc.valid : 0.0;
        double var = acc.valid > 1 ? std::max(0.0, (acc.sum_sq[k] - acc.valid * mean * mean) / (acc.valid - 1)) : 0.0;
        e.mean[k] = static_cast<float>(mean);
        e.variance[k] = static_cast<float>(var);
      }
    }
  });
  return out;
}

}  // namespace bakefarm
