// estimators.cpp: the per-texel sample loop of every irradiance and AO estimator.
#include "bake/estimators.h"

#include "bake/adaptive.h"
#include "bake/integrators.h"
#include "bake/lights.h"
#include "bake/radiance_cache.h"
#include "util/check.h"

#include <tbb/blocked_range.h>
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

}  // namespace

TexelEstimator::TexelEstimator(const Scene& scene, const Job& job)
    : scene_(scene), job_(job), ao_(std::make_unique<AoIntegrator>(scene, static_cast<float>(job.settings.ao_radius))) {
  if (job.product == Product::kIrradiance) {
    sky_ = std::make_unique<Sky>(job.lighting.sky);
    path_ = std::make_unique<IrradianceIntegrator>(scene, job.lighting, *sky_, job.settings);
    if (job.settings.estimator == Estimator::kCache) cache_ = shared_radiance_cache(scene, job);
  }
}

TexelEstimator::~TexelEstimator() = default;

SampleValue TexelEstimator::sample(const vec3& p, SampleStream& stream) const {
  if (!path_) return ao_->sample(p, stream);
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

TexelStats TexelEstimator::estimate(uint64_t key, int samples, const std::function<vec3(Sample2)>& position) const {
  const BakeSettings& s = job_.settings;
  AdaptiveRule rule(samples, s.target_rel_error, s.min_samples);
  const bool random = s.sampler == SamplerKind::kRandom;
  TexelStats acc;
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

std::vector<PointEstimate> estimate_points(const Scene& scene, const Job& job, const std::vector<vec3>& points,
                                           int samples) {
  CHECK(job.product != Product::kHeight);
  set_ftz_daz();
  TexelEstimator estimator(scene, job);
  std::vector<PointEstimate> out(points.size());
  tbb::parallel_for(tbb::blocked_range<size_t>(0, points.size(), 1), [&](const tbb::blocked_range<size_t>& r) {
    set_ftz_daz();
    for (size_t i = r.begin(); i != r.end(); ++i) {
      // Points have their own streams: "level" -1 never names a texel.
      const uint64_t key = texel_key(job.seed, job.product, -1, static_cast<int>(i), 0);
      const vec3 p = points[i];
      TexelStats acc = estimator.estimate(key, samples, [&](Sample2) { return p; });
      PointEstimate& e = out[i];
      e.valid = acc.valid;
      e.taken = acc.taken;
      for (int k = 0; k < 3; ++k) {
        e.mean[k] = static_cast<float>(acc.mean(k));
        e.variance[k] = static_cast<float>(acc.variance(k));
      }
    }
  });
  return out;
}

}  // namespace bakefarm
