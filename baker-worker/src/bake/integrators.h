// integrators.h: per-sample estimators of the three products.
//
// Each estimator takes one sample's stream and returns its value, or invalid when the sample
// started inside solid geometry.

#pragma once

#include "bake/job.h"
#include "bake/lights.h"
#include "bake/samplers.h"
#include "bake/scene.h"

#include <optional>

namespace bakefarm {

// A point is inside solid geometry when the nearest surface along its sample direction w, or
// along -w, is a back face: the line through p crosses the solid's boundary from inside on one
// side. Looking both ways catches terrain that runs through a building's interior (w hits the
// floor's front face, -w the roof's back face). Where two solids touch, their coplanar faces
// tie and the back face wins.
bool starts_inside(const Scene& scene, const vec3& p, const vec3& w, const SurfaceHit& first);

struct SampleValue {
  bool valid = false;
  vec3 value{0};
};

// A(p) = (1/4) * integral over the sphere of L_in(p, w) dw, one uniform direction per sample:
// the estimate is pi * L_in(p, w). L_in is path traced: emission and sky along the path, next
// event estimation of the sun and local lights at every vertex, Russian roulette after the
// third vertex. Direct sun and local light at p itself only with settings.include_direct.
// Emissive triangles and an envmap sky are also sampled by next-event estimation, at p and at
// every vertex, combined with the path's own hits of them by multiple importance sampling (power
// heuristic): light that a path finds by chance and light found by a shadow ray are each
// weighted, never counted twice. Scenes without emitters or envmap draw no extra numbers.
class IrradianceIntegrator {
 public:
  IrradianceIntegrator(const Scene& scene, const LightingSpec& lighting, const Sky& sky, const BakeSettings& settings);
  SampleValue sample(const vec3& p, SampleStream& stream) const;
  // The estimate of a valid sample at p whose first ray along the uniform direction w met
  // `first` (what sample() adds up after its validity test; TexelEstimator judges validity itself).
  vec3 value(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream) const;
  // Radiance arriving at p from direction w (first hit given), for tests and the reference.
  // `w_pdf` > 0: w was drawn with this density (per steradian) and p did next-event estimation of
  // emitters and sky (light_at_point), so emitters and sky hit by the first segment are MIS
  // weighted; 0: they count fully (the radiance cache's cell points).
  vec3 incoming(const SurfaceHit& first, const vec3& w, SampleStream& stream, float w_pdf = 0) const;
  // Next-event estimate of (1/4) * integral of L_in from emitters and an envmap sky at a
  // free-space point, MIS-weighted against uniform sphere directions (density 1 / 4 pi).
  vec3 light_at_point(const vec3& p, SampleStream& stream) const;
  // Whether next-event estimation of emitters or sky is done (the scene has some, settings allow).
  bool samples_emitters() const { return sample_emitters_; }
  bool samples_sky() const { return sample_sky_; }
  float emitter_share() const { return emitter_share_; }
  static constexpr float kMinEmitterShare = 0.1f;
  // Direct sun and local light at a free-space point (the include_direct term).
  vec3 direct_at_point(const vec3& p, SampleStream& stream) const;
  const Sky& sky() const { return sky_; }

 private:
  // Next event of emitters and sky from x: the sum over the two strategies of
  // L * pdf_path(w) / pdf_light(w) * MIS weight, where the path continues with pdf_path = cos / pi
  // about `normal` (a surface) or 1 / 4 pi (normal == nullptr: a free-space point).
  vec3 emitter_light(const vec3& x, const vec3* normal, SampleStream& stream) const;

  const Scene& scene_;
  const Sky& sky_;
  std::optional<SunSampler> sun_;
  LocalLights local_;
  BakeSettings settings_;
  EmissiveTriangles emitters_;
  bool sample_emitters_ = false, sample_sky_ = false;
  // Emitters are sampled at a vertex with this probability (their power's share of emitters,
  // sun and sky over the scene's footprint, at least kMinEmitterShare): by day they add little
  // light, and a shadow ray at every vertex would cost a third more time for it. MIS counts the
  // light strategy as `emitter_share_` samples, so the estimate stays unbiased.
  float emitter_share_ = 1;
};

// Fraction of directions unoccluded within `radius` (value in .x).
class AoIntegrator {
 public:
  AoIntegrator(const Scene& scene, float radius) : scene_(scene), radius_(radius) {}
  SampleValue sample(const vec3& p, SampleStream& stream) const;

 private:
  const Scene& scene_;
  float radius_;
};

// Highest geometry along a vertical ray down through (x, z); invalid when nothing is below.
class HeightIntegrator {
 public:
  explicit HeightIntegrator(const Scene& scene) : scene_(scene) {}
  SampleValue sample(float x, float z) const;
  static constexpr float kNoGeometry = -10000.0f;

 private:
  const Scene& scene_;
};

}  // namespace bakefarm
