// estimators.cpp: the per-texel sample loop of every irradiance and AO estimator.
#include "bake/estimators.h"

#include "bake/adaptive.h"
#include "bake/estimator_registry.h"
#include "bake/validity.h"
#include "util/check.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <pmmintrin.h>
#include <xmmintrin.h>

#include <algorithm>
#include <functional>
#include <memory>

namespace bakefarm {
namespace {

void set_ftz_daz() {
  _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
  _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
}

// Batch b of a texel draws from its own scrambling of the sequence (b = 0 is the texel's own
// key, so one batch is the stream of a bake without error batches).
uint64_t batch_key(uint64_t key, int b) {
  return b == 0 ? key : hash_combine(key, 0xba7c4000u + static_cast<uint32_t>(b));
}
// The second sample of an antithetic pair continues its path with numbers of its own.
constexpr uint64_t kOppositeStream = 0x0dd5a3e1u;

}  // namespace

TexelEstimator::TexelEstimator(const Scene& scene, const Job& job, Target target)
    : scene_(scene), job_(job), target_(target), estimator_(make_estimator(scene, job)) {}

TexelEstimator::~TexelEstimator() = default;

size_t TexelEstimator::times() const {
  return estimator_->times();
}

TexelStats TexelEstimator::estimate(uint64_t key, int samples, const std::function<vec3(Sample2)>& position) const {
  return estimate_times(key, samples, position)[0];
}

std::vector<TexelStats> TexelEstimator::estimate_times(uint64_t key, int samples,
                                                       const std::function<vec3(Sample2)>& position) const {
  const BakeSettings& s = job_.settings;
  const bool paired = s.validity == ValidityRule::kPaired;
  const int unit = paired ? 2 : 1;  // samples per sequence point
  const int batches = std::clamp(s.error_batches, 1, kMaxErrorBatches);
  const bool fixed_point = target_ == Target::kPoints && !(s.target_rel_error > 0);
  AdaptiveRule rule(samples, s.target_rel_error, s.min_samples, unit * batches, fixed_point ? 0 : s.min_valid_fraction,
                    fixed_point ? 1 : s.max_backface_fraction, estimator_->watched_range(), s.check_steps);
  const bool random = s.sampler == SamplerKind::kRandom;
  const size_t n = estimator_->times();
  CHECK(n >= 1 && n <= kMaxTimesOfDay);
  std::vector<TexelStats> acc(n, TexelStats(batches));
  // The times still sampling; each leaves at its own stop, as its lone job would.
  TimeMask active = n == 64 ? ~TimeMask(0) : (TimeMask(1) << n) - 1;
  auto each = [&](auto&& f) {
    for (TimeMask m = active; m; m &= m - 1) f(static_cast<size_t>(__builtin_ctzll(m)));
  };
  vec3 a[kMaxTimesOfDay], c[kMaxTimesOfDay];
  auto add = [&](size_t t, int b, const vec3& v) {
    CHECK(all_finite(v));
    acc[t].add(b, v, estimator_->watched(v));
  };
  // A dropped sample's next event at p (estimator_registry.h), into the sums only; zero adds
  // nothing, so where no light is seen along a kept direction (inside closed solids) the bytes
  // are those of a bake that skips dropped samples.
  auto add_dropped = [&](int b, const vec3& p, SampleStream& st) {
    if (!estimator_->dropped_values(p, st, active, a)) return;
    each([&](size_t t) {
      CHECK(all_finite(a[t]));
      if (max_component(a[t]) > 0) acc[t].add_dropped(b, a[t], estimator_->watched(a[t]));
    });
  };
  for (int i = 0, u = 0; i < samples && active; i += unit, ++u) {
    const int b = u % batches;
    const uint32_t index = static_cast<uint32_t>(u / batches);
    const uint64_t bkey = batch_key(key, b);
    SampleStream stream(bkey, index, random);
    const vec3 p = position(stream.next_2d());
    const Sample2 d = stream.next_2d();
    const vec3 w = uniform_sphere(d.u0, d.u1);
    const SurfaceHit first = scene_.intersect(p, w);
    const bool back = meets_inside(scene_, p, w, first);
    if (!paired || i + 1 == samples) {
      // One sample (an odd last sample of the paired rule is judged two-sided, with a probe).
      each([&](size_t t) {
        acc[t].taken = i + 1;
        acc[t].backface += back;
      });
      const bool valid =
          !back && (s.validity == ValidityRule::kWOnly || !meets_inside(scene_, p, -w, scene_.intersect(p, -w)));
      if (valid) {
        estimator_->values(p, w, first, stream, active, a);
        each([&](size_t t) { add(t, b, a[t]); });
      } else {
        add_dropped(b, p, stream);
      }
    } else {
      // An antithetic pair: each ray is one sample's first ray and the other's validity probe.
      const SurfaceHit opposite = scene_.intersect(p, -w);
      const bool back_opposite = meets_inside(scene_, p, -w, opposite);
      each([&](size_t t) {
        acc[t].taken = i + 2;
        acc[t].backface += back + back_opposite;
      });
      if (!back && !back_opposite) {
        estimator_->values(p, w, first, stream, active, a);
        SampleStream other(hash_combine(bkey, kOppositeStream), index, random);
        estimator_->values(p, -w, opposite, other, active, c);
        each([&](size_t t) {
          add(t, b, a[t]);
          add(t, b, c[t]);
        });
      } else {
        add_dropped(b, p, stream);
        SampleStream other(hash_combine(bkey, kOppositeStream), index, random);
        add_dropped(b, p, other);
      }
    }
    each([&](size_t t) {
      if (rule.stop(acc[t])) active &= ~(TimeMask(1) << t);
    });
  }
  for (TexelStats& x : acc)
    if (rule.inside(x)) x.declare_inside();
  return acc;
}

std::vector<PointEstimate> estimate_points(const Scene& scene, const Job& job, const std::vector<vec3>& points,
                                           int samples) {
  CHECK(job.product != Product::kHeight);
  set_ftz_daz();
  TexelEstimator estimator(scene, job, TexelEstimator::Target::kPoints);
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
        e.standard_error[k] = static_cast<float>(acc.standard_error(k));
      }
    }
  });
  return out;
}

}  // namespace bakefarm
