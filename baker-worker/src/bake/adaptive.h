// adaptive.h: when a texel may stop sampling (adaptive sampling to a target relative error).
//
// The decision depends only on the texel's own samples: checks happen at fixed sample counts
// (min_samples, 2 min_samples, 4 min_samples, ... up to the job's samples, powers of two times
// the minimum so that each prefix of the Sobol sequence stays stratified), and a texel stops at
// the first check where the relative standard error of its luminance mean is at most the
// target. Texels are independent, so tiling and thread count cannot change the result.
#pragma once

#include "util/math.h"

#include <algorithm>
#include <cmath>

namespace bakefarm {

class AdaptiveRule {
 public:
  // target <= 0: never stop early (every texel takes max_samples).
  AdaptiveRule(int max_samples, double target, int min_samples)
      : max_(max_samples),
        target_(target),
        min_(std::clamp(min_samples > 0 ? min_samples : std::max(16, max_samples / 16), 1, max_samples)) {}

  int max_samples() const { return max_; }
  int min_samples() const { return min_; }
  bool enabled() const { return target_ > 0; }

  // Whether `taken` is a sample count at which the rule looks at the statistics.
  bool is_check(int taken) const {
    if (!enabled() || taken < min_ || taken >= max_) return false;
    int c = min_;
    while (c < taken) c *= 2;
    return c == taken;
  }

  // Stop after `taken` samples, `valid` of them valid, with luminance sums `sum` and `sum_sq`?
  bool stop(int taken, int valid, double sum, double sum_sq) const {
    if (taken >= max_) return true;
    if (!is_check(taken)) return false;
    // A texel that is (almost) entirely inside solid geometry gets no better by sampling on.
    if (valid == 0) return true;
    if (valid < 8) return false;
    const double mean = sum / valid;
    const double var = std::max(0.0, (sum_sq - valid * mean * mean) / (valid - 1));
    if (!(mean > 0)) return var <= 0;  // black so far: stop only when it is uniformly black
    return std::sqrt(var / valid) <= target_ * mean;
  }

 private:
  int max_;
  double target_;
  int min_;
};

}  // namespace bakefarm
