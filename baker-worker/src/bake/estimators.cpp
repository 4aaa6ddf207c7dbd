// estimators.cpp: the per-texel sample loop of every irradiance and AO estimator.
#include "bake/estimators.h"

#include "bake/adaptive.h"
#include "bake/estimator_registry.h"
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
    : job_(job), estimator_(make_estimator(scene, job)) {}

TexelEstimator::~TexelEstimator() = default;

TexelStats TexelEstimator::estimate(uint64_t key, int samples, const std::function<vec3(Sample2)>& position) const {
  const BakeSettings& s = job_.settings;
  AdaptiveRule rule(samples, s.target_rel_error, s.min_samples);
  const bool random = s.sampler == SamplerKind::kRandom;
  TexelStats acc;
  for (int i = 0; i < samples; ++i) {
    SampleStream stream(key, static_cast<uint32_t>(i), random);
    vec3 p = position(stream.next_2d());
    SampleValue v = estimator_->sample(p, stream);
    acc.taken = i + 1;
    if (v.valid) {
      CHECK(all_finite(v.value));
      acc.add(v.value, estimator_->watched(v.value));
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
