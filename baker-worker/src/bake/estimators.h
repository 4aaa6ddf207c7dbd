// estimators.h: the texel estimators selected by a job's settings (docs/job-format.md,
// "Estimators"): the plain path tracer (the unbiased reference), the two-pass radiance-cache
// estimator (both registered by name in estimator_registry.h), adaptive sampling to a target
// relative error, centre-only samples and the independent-random sampler variant. `bake_tile` runs every irradiance and AO texel through
// `TexelEstimator`; the `points` command estimates A at arbitrary points with the same code.
#pragma once

#include "bake/bake.h"
#include "bake/job.h"
#include "bake/scene.h"

#include <functional>
#include <memory>
#include <vector>

namespace bakefarm {

class SampleEstimator;

// Running sums of one texel's (or point's) valid samples, in double so the order-fixed sum is
// exact enough; `lum` tracks the channel the adaptive rule watches.
struct TexelStats {
  dvec3 sum{0}, sum_sq{0};
  double lum = 0, lum_sq = 0;
  int valid = 0, taken = 0;  // valid samples, samples drawn
  void add(const vec3& v, double l) {
    dvec3 d(v);
    sum += d;
    sum_sq += d * d;
    lum += l;
    lum_sq += l * l;
    ++valid;
  }
  double mean(int k) const { return valid ? sum[k] / valid : 0.0; }
  double variance(int k) const {
    if (valid < 2) return 0.0;
    double m = mean(k);
    return std::max(0.0, (sum_sq[k] - valid * m * m) / (valid - 1));
  }
};

// One irradiance or AO job's estimator, the one its settings choose from the registry
// (estimator_registry.h), with the sample loop every estimator shares: sampler streams,
// adaptive stopping, order-fixed sums.
class TexelEstimator {
 public:
  TexelEstimator(const Scene& scene, const Job& job);
  ~TexelEstimator();
  // All samples of one texel or point: `position(u)` maps the first sample pair to a point.
  TexelStats estimate(uint64_t key, int samples, const std::function<vec3(Sample2)>& position) const;

 private:
  const Job& job_;
  std::unique_ptr<SampleEstimator> estimator_;
};

struct PointEstimate {
  vec3 mean{0}, variance{0};  // over the valid samples (variance: sample variance)
  int valid = 0, taken = 0;   // valid samples, samples drawn
};

// A (irradiance) or the unoccluded fraction (ao) at each point, with `samples` samples each
// (the job's settings choose the estimator; adaptive settings apply). Point i's stream is
// keyed by (seed, product, i), so the result does not depend on threads.
std::vector<PointEstimate> estimate_points(const Scene& scene, const Job& job, const std::vector<vec3>& points,
                                           int samples);

}  // namespace bakefarm
