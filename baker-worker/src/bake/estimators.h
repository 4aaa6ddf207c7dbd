// estimators.h: the texel estimators selected by a job's settings (docs/job-format.md,
// "Estimators"): the plain path tracer (the unbiased reference), the two-pass radiance-cache
// estimator (both registered by name in estimator_registry.h), adaptive sampling to a target
// relative error, centre-only samples and the independent-random sampler variant. `bake_tile`
// runs every irradiance and AO texel through
// `TexelEstimator`; the `points` command estimates A at arbitrary points with the same code.
#pragma once

#include "bake/adaptive.h"
#include "bake/bake.h"
#include "bake/job.h"
#include "bake/scene.h"

#include <functional>
#include <memory>
#include <vector>

namespace bakefarm {

class SampleEstimator;

// One irradiance or AO job's estimator, the one its settings choose from the registry
// (estimator_registry.h), with the sample loop every estimator shares: sampler streams,
// independently scrambled error batches, the validity rule (validity.h), adaptive stopping
// (adaptive.h), order-fixed sums.
class TexelEstimator {
 public:
  // Texels and points differ in one thing: a texel whose valid fraction is confidently below
  // min_valid_fraction stops early also at a fixed sample count (it will be filled, so more
  // samples are wasted); a point has no fill, so at a fixed count it takes all its samples.
  enum class Target { kTexels, kPoints };
  TexelEstimator(const Scene& scene, const Job& job, Target target = Target::kTexels);
  TexelEstimator(const TexelEstimator&) = delete;
  TexelEstimator& operator=(const TexelEstimator&) = delete;
  ~TexelEstimator();
  // All samples of one texel or point: `position(u)` maps the first sample pair to a point.
  // One entry per time of day of the job (job_lightings): the samples are shared, and a
  // texel samples on until every time has stopped, adding to a time only while it has not, so
  // each time's statistics are those of its own job alone.
  std::vector<TexelStats> estimate_times(uint64_t key, int samples, const std::function<vec3(Sample2)>& position) const;
  // The first (or only) time of day's.
  TexelStats estimate(uint64_t key, int samples, const std::function<vec3(Sample2)>& position) const;
  size_t times() const;

 private:
  const Scene& scene_;
  const Job& job_;
  Target target_;
  std::unique_ptr<SampleEstimator> estimator_;
};

struct PointEstimate {
  vec3 mean{0}, variance{0};  // over the valid samples (variance: sample variance)
  vec3 standard_error{0};     // of the mean, from the spread of the error batches (adaptive.h)
  int valid = 0, taken = 0;   // valid samples, samples drawn
};

// A (irradiance) or the unoccluded fraction (ao) at each point, with `samples` samples each
// (the job's settings choose the estimator; adaptive settings apply). Point i's stream is
// keyed by (seed, product, i), so the result does not depend on threads.
std::vector<PointEstimate> estimate_points(const Scene& scene, const Job& job, const std::vector<vec3>& points,
                                           int samples);

}  // namespace bakefarm
