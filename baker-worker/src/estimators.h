// estimators.h: the texel estimators selected by a job's settings (docs/job-format.md,
// "Estimators"): the plain path tracer (the unbiased reference), the two-pass radiance-cache
// estimator, adaptive sampling to a target relative error, centre-only samples and the
// independent-random sampler variant. `bake_tile` hands jobs with such settings to
// `bake_tile_extended`; the `points` command estimates A at arbitrary points with the same code.
#pragma once

#include "bake.h"
#include "job.h"
#include "scene.h"

#include <atomic>
#include <vector>

namespace bakefarm {

TileResult bake_tile_extended(const Scene& scene, const Job& job, const RowCallback& on_row,
                              const std::atomic<bool>* cancel);

struct PointEstimate {
  vec3 mean{0}, variance{0};  // over the valid samples (variance: sample variance)
  int valid = 0, taken = 0;   // valid samples, samples drawn
};

// A (irradiance) or the unoccluded fraction (ao) at each point, with `samples` samples each
// (the job's settings choose the estimator; adaptive settings apply). Point i's stream is
// keyed by (seed, product, i), so the result does not depend on threads.
std::vector<PointEstimate> estimate_points(const Scene& scene, const Job& job,
                                           const std::vector<vec3>& points, int samples);

}  // namespace bakefarm
