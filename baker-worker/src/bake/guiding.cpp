// guiding.cpp: the direction guide, its per-cell pilot and the guided estimator (guiding.h).
#include "bake/guiding.h"

#include "bake/estimator_registry.h"
#include "bake/lights.h"
#include "bake/validity.h"
#include "util/check.h"

#include <algorithm>
#include <atomic>
#include <cstring>

namespace bakefarm {

DirectionGuide::DirectionGuide(const std::vector<double>& weights) : cdf_(kBins + 1, 0.0f), pdf_(kBins, 0.0f) {
  CHECK(weights.empty() || weights.size() == static_cast<size_t>(kBins));
  double total = 0;
  for (double w : weights) {
    CHECK(w >= 0 && std::isfinite(w));
    total += w;
  }
  uniform_ = !(total > 0);
  const float bin_solid_angle = 4 * kPi / kBins;
  double run = 0;
  for (int b = 0; b < kBins; ++b) {
    const double share = uniform_ ? 1.0 / kBins : weights[b] / total;
    run += share;
    cdf_[b + 1] = static_cast<float>(run);
    pdf_[b] = static_cast<float>(share / bin_solid_angle);
  }
  cdf_[kBins] = 1.0f;
}

int DirectionGuide::bin(const vec3& w) {
  const int row = std::clamp(static_cast<int>((w.y + 1.0f) * 0.5f * kRows), 0, kRows - 1);
  const float phi = std::atan2(w.z, w.x);  // -pi..pi
  const int col = std::clamp(static_cast<int>((phi + kPi) * (0.5f * kInvPi) * kCols), 0, kCols - 1);
  return row * kCols + col;
}

vec3 DirectionGuide::sample(float pick, Sample2 within) const {
  // The first bin whose cumulative share exceeds pick; an empty bin is never chosen.
  int b = static_cast<int>(std::upper_bound(cdf_.begin() + 1, cdf_.end(), pick) - (cdf_.begin() + 1));
  b = std::min(b, kBins - 1);
  while (b > 0 && pdf_[b] <= 0) --b;  // pick at the rounded top of the CDF
  const int row = b / kCols, col = b % kCols;
  const float y = std::clamp(-1.0f + 2.0f * (row + within.u0) / kRows, -1.0f, 1.0f);
  const float phi = -kPi + 2.0f * kPi * (col + within.u1) / kCols;
  const float r = std::sqrt(std::fmax(0.0f, 1.0f - y * y));
  return vec3(r * std::cos(phi), y, r * std::sin(phi));
}

namespace {

constexpr uint64_t kGuideStream = 0x6a1de5eedull;
constexpr float kUniformPdf = 0.25f * kInvPi;

// A pilot finds a small bright patch in a few samples, each in one bin: spread each bin's weight
// over its neighbours ([1 2 1] x [1 2 1] / 16; columns wrap in phi, rows stop at the poles) so
// the guide covers the patch rather than the bins its few samples happened to fall in.
std::vector<double> smoothed(const std::vector<double>& w) {
  constexpr int R = DirectionGuide::kRows, C = DirectionGuide::kCols;
  constexpr double k[3] = {0.25, 0.5, 0.25};
  std::vector<double> out(w.size(), 0.0);
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) {
      const double v = w[r * C + c];
      if (v == 0) continue;
      double norm = 0;  // rows cut at a pole: the kept share, so the bin's weight is conserved
      for (int dr = -1; dr <= 1; ++dr)
        if (r + dr >= 0 && r + dr < R) norm += k[dr + 1];
      for (int dr = -1; dr <= 1; ++dr) {
        if (r + dr < 0 || r + dr >= R) continue;
        for (int dc = -1; dc <= 1; ++dc) out[(r + dr) * C + (c + dc + C) % C] += v * k[dr + 1] * k[dc + 1] / norm;
      }
    }
  return out;
}

uint32_t float_bits(float f) {
  uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
}

}  // namespace

std::atomic<uint64_t> GuideCache::next_id_{1};

GuideCache::GuideCache(const Scene& scene, const IrradianceIntegrator& path, const Job& job)
    : id_(next_id_++),
      scene_(scene),
      path_(path),
      validity_(job.settings.validity),
      random_(job.settings.sampler == SamplerKind::kRandom),
      seed_(hash_combine(mix64(job.seed), kGuideStream)),
      x0_(job.zone.x0),
      z0_(job.zone.z0) {
  const int size = job.zone.resolution > 0 ? job.zone.level_size(job.level) : 0;
  const double texel = size > 0 ? (job.zone.x1 - job.zone.x0) / size : 0;
  // A level smaller than a cell (the top of the mip chain) has cells of its own size.
  const int side = std::min(kGuideTexels, std::max(size, 1));
  cell_ = texel > 0 ? side * texel : 4.0;
  const double pilot = kGuidePilotShare * side * side * std::max(job.samples, 1);
  pilot_ =
      static_cast<int>(std::clamp(pilot, static_cast<double>(kGuidePilotMin), static_cast<double>(kGuidePilotMax)));
  const size_t n = path.times();
  all_ = n == 64 ? ~TimeMask(0) : (TimeMask(1) << n) - 1;
}

bool GuideCache::kept(const vec3& p, const vec3& d, const SurfaceHit& first) const {
  if (meets_inside(scene_, p, d, first)) return false;
  return validity_ == ValidityRule::kWOnly || !meets_inside(scene_, p, -d, scene_.intersect(p, -d));
}

const DirectionGuide& GuideCache::at(const vec3& p) const {
  const Key key{static_cast<int64_t>(std::floor((p.x - x0_) / cell_)),
                static_cast<int64_t>(std::floor((p.z - z0_) / cell_)), float_bits(p.y)};
  // A texel's samples ask for the same cell again and again: each thread remembers its last one
  // (by the cache's id, never reused), so the lock is taken once per cell, not per sample.
  struct Last {
    uint64_t cache = 0;
    Key key;
    const DirectionGuide* guide = nullptr;
  };
  thread_local Last last;
  if (last.cache == id_ && last.key == key) return *last.guide;
  Cell* cell;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    std::unique_ptr<Cell>& c = cells_[key];
    if (!c) c = std::make_unique<Cell>();
    cell = c.get();
  }
  std::call_once(cell->once, [&] { cell->guide = std::make_unique<DirectionGuide>(learn(key)); });
  last = {id_, key, cell->guide.get()};
  return *cell->guide;
}

DirectionGuide GuideCache::learn(const Key& key) const {
  // Uniform samples at points of the cell; each kept one adds its path radiance (MIS-weighted
  // against the point's next event, as the estimate carries it) to the bin of its direction.
  const auto [cx, cz, ybits] = key;
  float y;
  std::memcpy(&y, &ybits, sizeof y);
  const uint64_t cell_key =
      hash_combine(hash_combine(hash_combine(seed_, static_cast<uint64_t>(cx)), static_cast<uint64_t>(cz)), ybits);
  std::vector<double> weights(DirectionGuide::kBins, 0.0);
  vec3 out[kMaxTimesOfDay];
  for (uint32_t i = 0; i < static_cast<uint32_t>(pilot_); ++i) {
    SampleStream stream(cell_key, i, random_);
    const Sample2 at = stream.next_2d();
    const vec3 p(static_cast<float>(x0_ + (cx + at.u0) * cell_), y, static_cast<float>(z0_ + (cz + at.u1) * cell_));
    const Sample2 d = stream.next_2d();
    const vec3 w = uniform_sphere(d.u0, d.u1);
    const SurfaceHit first = scene_.intersect(p, w);
    if (!kept(p, w, first)) continue;
    path_.incoming(first, w, stream, kUniformPdf, all_, out);
    double l = 0;
    for (size_t t = 0; t < path_.times(); ++t) l += std::fmax(0.0f, luminance(out[t]));
    if (std::isfinite(l)) weights[DirectionGuide::bin(w)] += l;
  }
  return DirectionGuide(smoothed(weights));
}

namespace {

class GuidedPathEstimator : public SampleEstimator {
 public:
  GuidedPathEstimator(const Scene& scene, const Job& job)
      : scene_(scene),
        include_direct_(job.settings.include_direct),
        skies_(make_skies(job)),
        path_(scene, job_lightings(job), sky_pointers(skies_), job.settings),
        guides_(scene, path_, job) {}
  size_t times() const override { return path_.times(); }

  // A kept sample: the point's next event, then the guided term (the uniform part reuses w and
  // its first hit), then the direct term, in that slot order.
  void values(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream, TimeMask active,
              vec3* out) const override {
    path_.light_at_point(p, stream, active, out);
    guided_term(p, &w, &first, stream, active, out);
    if (include_direct_) {
      const Sample2 u = stream.next_2d();
      for_each_time(active, [&](size_t t) { out[t] += path_.direct_at_point(t, p, u); });
    }
  }
  // A dropped sample: the next event and the guided term when the guide part was chosen.
  bool dropped_values(const vec3& p, SampleStream& stream, TimeMask active, vec3* out) const override {
    path_.light_at_point(p, stream, active, out);
    guided_term(p, nullptr, nullptr, stream, active, out);
    return true;
  }
  double watched(const vec3& value) const override { return luminance(value); }

 private:
  // Adds (1/4) L(w') / q(w') for the mixture's direction w' when the rule keeps it. `w` null:
  // the sample's own uniform direction was dropped, so its part adds nothing.
  void guided_term(const vec3& p, const vec3* w, const SurfaceHit* first, SampleStream& stream, TimeMask active,
                   vec3* out) const {
    const DirectionGuide& guide = guides_.at(p);
    const Sample2 choice = stream.next_2d();
    const Sample2 within = stream.next_2d();
    vec3 d;
    SurfaceHit hit;
    if (guide.uniform() || choice.u0 < kUniformShare) {
      if (!w) return;
      d = *w;
      hit = *first;
    } else {
      d = guide.sample(choice.u1, within);
      hit = scene_.intersect(p, d);
      if (!guides_.kept(p, d, hit)) return;
    }
    // The uniform guide is the uniform estimator itself (weight pi, every sample its own w).
    const float q = guide.uniform() ? kUniformPdf : kUniformShare * kUniformPdf + (1 - kUniformShare) * guide.pdf(d);
    vec3 L[kMaxTimesOfDay];
    path_.incoming(hit, d, stream, kUniformPdf, active, L);
    const float scale = 0.25f / q;
    for_each_time(active, [&](size_t t) { out[t] += scale * L[t]; });
  }

  const Scene& scene_;
  bool include_direct_;
  std::vector<std::unique_ptr<Sky>> skies_;  // before path_, which holds references to them
  IrradianceIntegrator path_;
  GuideCache guides_;
};

}  // namespace

std::unique_ptr<SampleEstimator> make_guided_estimator(const Scene& scene, const Job& job) {
  return std::make_unique<GuidedPathEstimator>(scene, job);
}

}  // namespace bakefarm
