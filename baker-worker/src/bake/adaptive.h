// adaptive.h: a texel's running statistics, its honest standard error, and when it may stop
// sampling (adaptive sampling to a target relative error).
//
// The standard error. A texel's samples are K independently scrambled batches (sample unit u
// belongs to batch u % K, and is point u / K of that batch's own Owen-scrambled Sobol sequence;
// a unit is one sample, or one antithetic pair under the paired validity rule). Each batch is an
// independent randomised-QMC estimate, so the spread of the K batch estimates measures the error
// of their combination, stratification included; sqrt(var / n) of the pooled samples does not
// (it assumes independent samples and overstates the error of stratified ones many times over).
// With invalid samples the texel mean is a ratio (sum of values / number of valid samples), so
// the error is the ratio estimator's: se^2 = K / (K - 1) * sum_b (S_b - R V_b)^2 / V^2, with S_b,
// V_b the batch's value sum and valid count, R = S / V. K = 1 falls back to sqrt(var / n).
//
// The stopping rule depends only on the texel's own samples: checks happen at fixed sample counts
// (min_samples, 2 min_samples, 4 min_samples, ... up to the job's samples, min_samples a multiple
// of K units, so that each batch's prefix of its Sobol sequence stays a power of two; with
// `check_steps` S > 1 the convergence test also runs S - 1 times between two of them, at c + i c / S
// rounded up to whole rounds, where each batch's prefix is a power of two and part of the next
// net; the inside and invalid rules run at the doublings of min(min_samples, 64), so that a later
// first convergence check does not keep texels inside solids sampling), and a texel stops at the
// first check where
//   - it is declared inside: the share of its sample directions that first meet a back face is
//     above max_backface_fraction by three binomial standard deviations (the texel rule), or
//   - it is declared invalid: its valid fraction is below min_valid_fraction by a margin that
//     0 of 3 / min_valid_fraction samples would give (a texel that is almost all inside solid
//     geometry gets no better by sampling on), or
//   - it is converged (only with a target): at least min_samples / 2 valid samples, every batch has valid samples,
//     light was found (an all-zero start is never "converged": no light found yet is not a
//     measurement of zero), and the relative standard error of its luminance is at most the
//     target. For a bounded estimator (AO: every sample 0 or 1, `sample_range` 1) the error
//     counted is at least sample_range / valid, one sample's worth: the batch spread cannot see
//     below it, and at few samples the stratification can make every batch read the same
//     (harbour's AO: texels with 16 pairs, each batch 1 of 4 unoccluded, stated 0, real 11 %).
// Texels are independent, so tiling and thread count cannot change the result.
#pragma once

#include "util/math.h"

#include <algorithm>
#include <array>
#include <cmath>

namespace bakefarm {

// At most this many independently scrambled batches per texel or point (settings.error_batches).
constexpr int kMaxErrorBatches = 64;
// The most convergence checks per doubling of the samples (job setting `check_steps`).
constexpr int kMaxCheckSteps = 8;
// The inside and invalid rules' first check when min_samples is larger (samples, rounded up to whole
// rounds): 64, where they were before the final's first convergence check moved to 512.
constexpr int kFirstValidityCheck = 64;

// Running sums of one texel's (or point's) samples, in double so the order-fixed sum is exact
// enough; `lum` tracks the channel the adaptive rule watches.
struct TexelStats {
  struct Batch {
    dvec3 sum{0};
    double lum = 0;
    int valid = 0;
  };
  dvec3 sum{0}, sum_sq{0};
  double lum = 0, lum_sq = 0;
  int valid = 0, taken = 0;  // valid samples, samples drawn
  int backface = 0;          // samples whose direction first met a back face
  int batches = 1;
  std::array<Batch, kMaxErrorBatches> batch{};

  explicit TexelStats(int k = 1) : batches(std::clamp(k, 1, kMaxErrorBatches)) {}

  // A kept sample: a dropped one's sums, and it counts as valid.
  void add(int b, const vec3& v, double l) {
    add_dropped(b, v, l);
    ++valid;
    ++batch[b].valid;
  }
  // A dropped sample's share of the ratio's numerator (the point's next event of emitters along
  // kept directions, integrators.h): into the sums, not the valid counts. Its square goes into
  // sum_sq, so the K = 1 error stays the ratio estimator's, sum (y - R x)^2 / V^2.
  void add_dropped(int b, const vec3& v, double l) {
    dvec3 d(v);
    sum += d;
    sum_sq += d * d;
    lum += l;
    lum_sq += l * l;
    batch[b].sum += d;
    batch[b].lum += l;
  }
  double mean(int k) const { return valid ? sum[k] / valid : 0.0; }
  // Sample variance of the valid samples of channel k.
  double variance(int k) const {
    if (valid < 2) return 0.0;
    double m = mean(k);
    return std::max(0.0, (sum_sq[k] - valid * m * m) / (valid - 1));
  }
  // Standard error of the texel mean of channel k (see the top of this file).
  double standard_error(int k) const {
    if (batches == 1) return valid ? std::sqrt(variance(k) / valid) : 0.0;
    return ratio_error(sum[k], [&](const Batch& b) { return b.sum[k]; });
  }
  double lum_standard_error() const {
    if (batches == 1) {
      if (valid < 2) return 0.0;
      double m = lum / valid;
      return std::sqrt(std::max(0.0, (lum_sq - valid * m * m) / (valid - 1)) / valid);
    }
    return ratio_error(lum, [](const Batch& b) { return b.lum; });
  }
  bool every_batch_has_valid_samples() const {
    for (int b = 0; b < batches; ++b)
      if (batch[b].valid == 0) return false;
    return true;
  }
  // The texel rule decided "inside": forget its samples (it is filled from its neighbours).
  void declare_inside() {
    const int t = taken, k = backface, n = batches;
    *this = TexelStats(n);
    taken = t;
    backface = k;
  }

 private:
  template <class Get>
  double ratio_error(double total, Get get) const {
    if (valid == 0) return 0.0;
    const double r = total / valid;
    double ss = 0;
    for (int b = 0; b < batches; ++b) {
      const double d = get(batch[b]) - r * batch[b].valid;
      ss += d * d;
    }
    return std::sqrt(batches / (batches - 1.0) * ss) / valid;
  }
};

class AdaptiveRule {
 public:
  // target <= 0: a texel never stops as converged; it still stops when declared inside or
  // invalid (with a fixed sample count too: more samples do not make it valid, and AO at 2,048
  // samples spent 38 % of its level-0 rays on texels inside solids). `granularity`: samples per
  // round of all batches (K units); checks are multiples of it.
  // `sample_range`: the most one sample's value can differ from another's (AO: 1), the stated
  // error's floor per valid sample; 0: unbounded (irradiance), no floor.
  // `check_steps`: convergence checks per doubling of the samples (1: at the doubling checks only).
  // A texel whose error reaches the target between two doublings stops at the next of these
  // rather than at the doubling (the samples taken past the need fall from 1/ln 2 = 1.44 of it
  // to about 1.2 at 2); the inside and invalid rules keep their own doublings, so their error rates
  // are the same whatever the steps.
  AdaptiveRule(int max_samples, double target, int min_samples, int granularity = 1, double min_valid_fraction = 0,
               double max_backface_fraction = 1, double sample_range = 0, int check_steps = 1)
      : max_(max_samples),
        target_(target),
        granularity_(std::max(1, granularity)),
        check_steps_(std::max(1, check_steps)),
        min_valid_fraction_(min_valid_fraction),
        max_backface_fraction_(max_backface_fraction),
        sample_range_(sample_range),
        checks_(target > 0 || min_valid_fraction > 0 || max_backface_fraction < 1) {
    const int g = granularity_;
    int m = min_samples > 0 ? min_samples : std::max(16, max_samples / 16);
    m = (m + g - 1) / g * g;  // whole rounds of every batch
    min_ = std::clamp(m, 1, std::max(1, max_samples));
    // A later first convergence check must not keep a texel inside solids sampling: the inside and
    // invalid rules start at kFirstValidityCheck whatever min_samples is (or at min_samples below it).
    validity_min_ = std::min(min_, (kFirstValidityCheck + g - 1) / g * g);
  }

  int max_samples() const { return max_; }
  int min_samples() const { return min_; }
  bool enabled() const { return target_ > 0; }

  // Whether `taken` is a count at which the inside and invalid rules look at the statistics: the
  // doublings of the first validity check.
  bool is_check(int taken) const { return checks_ && is_doubling(validity_min_, taken); }

  // Whether `taken` is a count at which the convergence test runs: a doubling of min_samples, or
  // one of the check_steps - 1 counts between two doublings, c + i * step with step = c / S
  // rounded up to whole rounds (fewer in between when rounding makes step * S > c).
  bool is_convergence_check(int taken) const {
    if (!enabled() || taken < min_ || taken >= max_) return false;
    if (is_doubling(min_, taken)) return true;
    if (check_steps_ == 1) return false;
    int c = min_;
    while (2 * c <= taken) c *= 2;  // the doubling just below: c < taken < 2c
    const int step = (c / check_steps_ + granularity_ - 1) / granularity_ * granularity_;
    return step > 0 && (taken - c) % step == 0 && taken < 2 * c;
  }

  // The texel rule, on all samples taken: more than max_backface_fraction of the sample
  // directions first met a back face.
  bool inside(const TexelStats& s) const {
    return max_backface_fraction_ < 1 && s.taken > 0 && s.backface > max_backface_fraction_ * s.taken;
  }

  bool stop(const TexelStats& s) const {
    if (s.taken >= max_) return true;
    if (is_check(s.taken) && invalid(s)) return true;
    return is_convergence_check(s.taken) && converged(s);
  }

 private:
  // The inside and invalid rules of a check (the class comment).
  bool invalid(const TexelStats& s) const {
    const double n = s.taken;
    if (max_backface_fraction_ < 1) {
      const double p = s.backface / n;
      if (s.backface - 3 * std::sqrt(n * p * (1 - p)) > max_backface_fraction_ * n) return true;
    }
    // Zero valid samples out of 3 / f give a one-sided ~95 % bound below f; more valid ones need
    // proportionally more samples.
    return min_valid_fraction_ > 0 &&
           s.valid + 3 + 3 * std::sqrt(static_cast<double>(s.valid)) < min_valid_fraction_ * n;
  }

  bool is_doubling(int first, int taken) const {
    if (taken < first || taken >= max_) return false;
    int c = first;
    while (c < taken) c *= 2;
    return c == taken;
  }

  // The convergence test of a check (the class comment).
  bool converged(const TexelStats& s) const {
    if (!enabled() || 2 * s.valid < min_ || !s.every_batch_has_valid_samples()) return false;
    if (!(s.lum > 0)) return false;  // no light found yet is not "converged"
    const double se = std::max(s.lum_standard_error(), sample_range_ / s.valid);
    return se <= target_ * (s.lum / s.valid);
  }

  int max_;
  double target_;
  int granularity_, check_steps_;
  int min_ = 1, validity_min_ = 1;
  double min_valid_fraction_, max_backface_fraction_;
  double sample_range_;  // 0: no floor on the stated error
  bool checks_;          // whether any stop before max_samples can happen
};

}  // namespace bakefarm
