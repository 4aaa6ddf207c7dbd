// guiding.h: path guiding of the first direction from a free-space point (issue 13, night).
//
// At night most of the light at the noisiest points comes from spot lights bounced once off
// small bright patches, which a uniform first direction finds only by chance (next-event
// estimation at p samples the emitters, not the surfaces they light). The "guided" estimator
// learns where that light comes from and sends the first direction there more often:
//
//   - A guide is a piecewise-constant density over the sphere: DirectionGuide::kRows x kCols
//     equal-area bins (rows in cos theta, columns in phi), each bin's share the path radiance
//     that a pilot found through it.
//   - Neighbouring texels share one guide: a cell of kGuideTexels x kGuideTexels texels of the
//     job's level, in world space (the zone's grid), at the point's height. Its pilot is
//     uniform samples at points of the cell (kGuidePilotShare of their samples), from streams
//     keyed by (seed, cell) alone, so a guide does not depend on tiles, threads or which texel
//     asked first: same bytes.
//   - The first direction is drawn from the defensive mixture q = a / 4pi + (1 - a) g (a =
//     kUniformShare; the uniform part is the sample's own w), and the path term is weighted by
//     (1/4) / q(w') (one-sample MIS with the mixture density). q >= a / 4pi bounds the variance
//     at 1 / a times the uniform estimator's where the guide is wrong.
//
// Unbiased for every guide, so the pilot's own noise adds no bias. The texel mean stays the
// ratio of the sums to the valid count (estimators.cpp): the count comes from the uniform w as
// before, and every sample adds its guided term to the sums, also one the validity rule drops
// (a guided direction the rule keeps counts whatever w was), as light_at_point does. The stated
// error stays honest: the guide is fixed before the texel's samples (the pilot's streams are not
// the texel's), so the error batches are independent scramblings given the guide, and the pilot
// samples are not reused in the estimate.
//
// Emitters and sky hit by the first segment keep the MIS weight against the uniform density that
// light_at_point uses (the weights still sum to one per direction, which is all MIS needs).
// With several times of day the guide learns from their summed luminance, so a time's bytes then
// depend on the job's set of times (unlike the path estimator's).
#pragma once

#include "bake/estimator_registry.h"
#include "bake/integrators.h"
#include "bake/job.h"
#include "bake/samplers.h"
#include "bake/scene.h"

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <tuple>
#include <vector>

namespace bakefarm {

// A piecewise-constant density over the sphere on equal-area bins.
class DirectionGuide {
 public:
  static constexpr int kRows = 16, kCols = 32, kBins = kRows * kCols;
  // From non-negative per-bin weights; all zero (or none): the uniform density.
  explicit DirectionGuide(const std::vector<double>& weights = {});
  static int bin(const vec3& w);
  // Density per steradian at w.
  float pdf(const vec3& w) const { return pdf_[bin(w)]; }
  // A direction drawn from the density: `pick` chooses the bin, `within` the point in it.
  vec3 sample(float pick, Sample2 within) const;
  bool uniform() const { return uniform_; }

 private:
  std::vector<float> cdf_;  // kBins + 1 entries, cdf_[kBins] == 1
  std::vector<float> pdf_;  // per bin, per steradian
  bool uniform_ = true;
};

// Path guiding knobs (constants: the chart chose them, docs/results.md).
constexpr int kGuideTexels = 4;  // a guide cell is this many texels a side (at most the level)
// The pilot of a cell takes this share of its texels' samples (texels x job.samples),
// within kGuidePilotMin..kGuidePilotMax: a guide that costs about 6 % of the bake.
constexpr double kGuidePilotShare = 1.0 / 16;
constexpr int kGuidePilotMin = 256, kGuidePilotMax = 4096;
constexpr float kUniformShare = 0.5f;  // the mixture's uniform part

// The guides of one job, learnt lazily per cell (thread-safe, each cell once).
class GuideCache {
 public:
  GuideCache(const Scene& scene, const IrradianceIntegrator& path, const Job& job);
  const DirectionGuide& at(const vec3& p) const;
  // Whether direction d from p is kept by the validity rule, `first` its first hit.
  bool kept(const vec3& p, const vec3& d, const SurfaceHit& first) const;

 private:
  using Key = std::tuple<int64_t, int64_t, uint32_t>;  // cell x, cell z, height bits
  struct Cell {
    std::once_flag once;
    std::unique_ptr<DirectionGuide> guide;
  };
  DirectionGuide learn(const Key& key) const;

  static std::atomic<uint64_t> next_id_;
  const uint64_t id_;  // names this cache in each thread's memory of its last cell
  const Scene& scene_;
  const IrradianceIntegrator& path_;
  ValidityRule validity_;
  bool random_;
  uint64_t seed_;
  int pilot_;  // samples per cell
  double x0_, z0_, cell_;
  TimeMask all_;
  mutable std::mutex mutex_;
  mutable std::map<Key, std::unique_ptr<Cell>> cells_;
};

// The registry's "guided" irradiance estimator: the path tracer with a guided first direction.
std::unique_ptr<SampleEstimator> make_guided_estimator(const Scene& scene, const Job& job);

}  // namespace bakefarm
