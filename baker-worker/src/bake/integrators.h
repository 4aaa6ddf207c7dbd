// integrators.h: per-sample estimators of the three products.
//
// Each estimator takes one sample's stream and returns its value, or invalid when the sample
// started inside solid geometry.

#pragma once

#include "bake/job.h"
#include "bake/lights.h"
#include "bake/samplers.h"
#include "bake/scene.h"

#include <cstdint>
#include <optional>
#include <vector>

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

// The times of day one pass evaluates (a bit per time, as an index into the integrator's list).
using TimeMask = uint64_t;

// f(t) for each time t whose bit is set in `active`, lowest first.
template <class F>
inline void for_each_time(TimeMask active, F&& f) {
  for (TimeMask m = active; m; m &= m - 1) f(static_cast<size_t>(__builtin_ctzll(m)));
}

// One time of day's lights as the path tracer evaluates them at a vertex: its sun, local
// lights and sky, whether its sky is importance sampled, and its emitters' share (below).
struct TimeLights {
  TimeLights(const Scene& scene, const LightingSpec& lighting, const Sky& sky, const BakeSettings& settings,
             bool sample_emitters, double emitter_power);
  const Sky& sky;
  std::optional<SunSampler> sun;
  LocalLights local;
  bool sample_sky = false;
  // Emitters are sampled at a vertex with this probability (their power's share of emitters,
  // sun and sky over the scene's footprint, at least kMinEmitterShare): by day they add little
  // light, and a shadow ray at every vertex would cost a third more time for it. MIS counts the
  // light strategy as `emitter_share` samples, so the estimate stays unbiased.
  float emitter_share = 1;
};

// A(p) = (1/4) * integral over the sphere of L_in(p, w) dw, one uniform direction per sample:
// the estimate is pi * L_in(p, w). L_in is path traced: emission and sky along the path, next
// event estimation of the sun and local lights at every vertex, Russian roulette after the
// third vertex. Direct sun and local light at p itself only with settings.include_direct.
// Emissive triangles and an envmap sky are also sampled by next-event estimation, at p and at
// every vertex, combined with the path's own hits of them by multiple importance sampling (power
// heuristic): light that a path finds by chance and light found by a shadow ray are each
// weighted, never counted twice.
//
// Several times of day in one pass (docs/job-format.md, "Times of day in one pass"): the path's
// geometry (its directions, throughput and Russian roulette) does not depend on the lighting,
// so one path serves every time; at each vertex each time's sun, local lights, emitters and sky
// are evaluated with that time's MIS weights. Every random number has a fixed slot whatever the
// lighting: a vertex takes six pairs of its stream in a fixed order (sun, local light and
// roulette, emitter pick, emitter point, sky, bounce) whether or not a time uses them, and the
// point's own next event three (pick, point, sky). So time t's estimate uses exactly the
// numbers, and the arithmetic, of a pass of time t alone: its bytes are the same baked alone
// or with others.
class IrradianceIntegrator {
 public:
  // The surface points one sample's light connections reached (light_at_point), for the
  // first-hit connections. Lamp vertices per time of day (each time its own lights), the
  // emitter's shared (its geometry is the same for every time).
  // The surface point y a light connection reached (light_at_point), kept for the first-hit
  // connections to the path's vertices (below).
  struct LightVertex {
    vec3 position, normal;
    // The light leaving y towards any point, over the density that made y: lamp
    // albedo / pi * I / (pick * emission pdf); emitter albedo * L_e / pdf_area (shares left out).
    vec3 weight;
    // The connection's density per unit area at y (its share left out); for an emitter, its
    // point's density from y and that of y's bounce reaching it; for a lamp, which one.
    float light_area_pdf, e_from_y, e_by_bounce;
    uint32_t light;
  };
  // One sample's: a lamp's per time of day (each time its own lights; bit t of `lamps` when
  // set), the emitter's for all (its geometry is the same for every time). Left uninitialised
  // but for the flags: a sample makes one.
  struct LightVertices {
    Sample2 choose{0, 0};
    TimeMask lamps = 0;
    bool has_emitter = false;
    LightVertex lamp[kMaxTimesOfDay];
    LightVertex emitter;
  };
  // One time of day.
  IrradianceIntegrator(const Scene& scene, const LightingSpec& lighting, const Sky& sky, const BakeSettings& settings);
  // Several (at most kMaxTimesOfDay): lightings[t] lit under skies[t].
  IrradianceIntegrator(const Scene& scene, const std::vector<const LightingSpec*>& lightings,
                       const std::vector<const Sky*>& skies, const BakeSettings& settings);
  size_t times() const { return times_.size(); }

  // Every time in `active`: the estimate of a valid sample at p whose first ray along the
  // uniform direction w met `first`, into out[t] (out has times() entries; others untouched).
  void values(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream, TimeMask active,
              vec3* out) const;
  // Radiance arriving from direction w (first hit given) for every time in `active`, into out[t]
  // (set, not added). `w_pdf` > 0: w was drawn with this density (per steradian) and p did next
  // event estimation of emitters and sky (light_at_point), so emitters and sky hit by the first
  // segment are MIS weighted; 0: they count fully (the radiance cache's cell points).
  // `origin`: the free-space point p the first segment left (values()), for the light
  // connections' MIS weight at the first vertex; nullptr: none (no connections made from it).
  // `vertices`: the sample's light connections (light_at_point), connected to the first hit.
  void incoming(const SurfaceHit& first, const vec3& w, SampleStream& stream, float w_pdf, TimeMask active, vec3* out,
                const vec3* origin = nullptr, const LightVertices* vertices = nullptr) const;

  // Time 0 alone (tests, the reference, the radiance cache):
  SampleValue sample(const vec3& p, SampleStream& stream) const;
  vec3 value(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream) const;
  vec3 incoming(const SurfaceHit& first, const vec3& w, SampleStream& stream, float w_pdf = 0) const;
  // Next-event estimate of (1/4) * integral of L_in from emitters and an envmap sky at a
  // free-space point, MIS-weighted against uniform sphere directions (density 1 / 4 pi), over
  // the directions the validity rule keeps: a light direction counts only if a sample along it
  // would be kept (its first hit is no back face, which the unoccluded shadow ray already says;
  // under paired and two_sided also -direction's). The texel mean is the mean of L_in over the
  // kept directions, a ratio (sum / kept count); this term is the emitters' share of its
  // numerator, so every sample adds it, also one the rule drops (TexelEstimator): then the
  // uniform ray and the light sample estimate the same integral, and MIS weights sum to one.
  vec3 light_at_point(const vec3& p, SampleStream& stream) const;
  // The same for every time in `active`, into out[t], from the stream's first three slots (as
  // values() draws them), plus the light connections of each time with local lights (below).
  void light_at_point(const vec3& p, SampleStream& stream, TimeMask active, vec3* out) const;
  // Whether light_at_point is ever non-zero (emitters, light connections or some time's sky are
  // sampled).
  bool samples_at_point() const;

  // Light connections (settings.light_connections): at night most of the light at the noisiest
  // points is a local light's bounce off a small bright patch (a spot light's pool) that the
  // uniform first direction finds only by chance. Each sample also leaves a local light along a
  // direction it emits into, and connects the surface it first meets (y) to p by a ray: the
  // strategy of a light tracer, whose samples fall where the light falls. Its estimate of the
  // one-bounce path p -> y -> light is combined with the path tracer's (a uniform first
  // direction, then the light's next event at y) by MIS, power heuristic over their densities
  // per unit area at y; a connection counts only along a direction the validity rule keeps, and,
  // like the emitters' next event, every sample adds it (light_at_point). The light is chosen at
  // p in proportion to its power over the squared distance (at least 1 m^2). Its numbers are two
  // pairs of a stream of their own (SampleStream::derived), the same for every time of day: the
  // path's numbers and bytes without local lights do not move.
  //
  // Emissive triangles the same way (with emitter next-event estimation on): a point on an
  // emitter chosen as a vertex's next event would choose it from p (by power, or by its
  // cluster's distance with emitters_by_contribution), a cosine-weighted direction from it, the
  // surface y it first meets connected to p. Three strategies make the path p -> y -> emitter:
  // the next event at y, the bounce from y that hits the emitter, and this one; each is weighted
  // by the power heuristic over the three densities (per unit area at y and at the emitter). As
  // the next event, the connection is made with probability `emitter_share` (its own number) and
  // counts as that many samples; its geometry does not depend on the time of day. Where a time has
  // both, a sample makes one of the two connections (local_connection_share), each counted as
  // that share of the samples.
  //
  // Connected vertices (settings.connected_vertices = N, with light_connections): the same
  // surface point y is also connected to each of the path's first N surface points x0 .. x(N-1),
  // by a shadow ray each, which makes the paths p -> x0 .. xk -> y -> light of a light tracer.
  // Where light reaches p only over two bounces (a lit pool seen in a wall beside p) that path is
  // most of the noise, and the path tracer finds y only when x0's bounce lands in the pool. The
  // connection at xk is weighted by MIS against the path's next event at its vertex k + 1 (and,
  // for emitters, its bounce from there that hits the emitter), as the connection to p is against
  // the first vertex's; Russian roulette (from the third vertex) is left out of all of these
  // weights alike, so they still sum to one.
  bool connects_lights() const { return connect_local_ || connect_emitters_; }

  // light_at_point, also keeping the connections' surface points in `vertices` (when not null).
  void light_at_point(const vec3& p, SampleStream& stream, TimeMask active, vec3* out, LightVertices* vertices) const;
  // Direct sun and local light at a free-space point (the include_direct term).
  vec3 direct_at_point(const vec3& p, SampleStream& stream) const;
  // The same for time t, with the one pair of numbers it takes.
  vec3 direct_at_point(size_t t, const vec3& p, Sample2 u) const;

  // Whether next-event estimation of emitters or (time 0's) sky is done.
  bool samples_emitters() const { return sample_emitters_; }
  bool samples_sky() const { return times_[0].sample_sky; }
  float emitter_share() const { return times_[0].emitter_share; }
  static constexpr float kMinEmitterShare = 0.1f;
  const Sky& sky() const { return times_[0].sky; }

 private:
  // The numbers of one next event of emitters and sky (three fixed slots). Whether emitters are
  // sampled takes the pick's first number; the rest of the pick and the emitter's point are drawn
  // only when they are (by day one vertex in ten): their slots are kept, and pick() and point()
  // compute them from the stream, the same numbers as if drawn in order.
  struct EmitterNumbers {
    float choose = 0;  // pick().u0
    Sample2 sky;
    const SampleStream* stream = nullptr;
    uint32_t pick_slot = 0, point_slot = 0;
    Sample2 pick() const { return stream->at(pick_slot); }
    Sample2 point() const { return stream->at(point_slot); }
  };
  EmitterNumbers emitter_numbers(SampleStream& stream, TimeMask active) const;
  // Next event of emitters and sky from x for time t: the sum over the two strategies of
  // L * pdf_path(w) / pdf_light(w) * MIS weight, where the path continues with pdf_path = cos / pi
  // about `normal` (a surface) or 1 / 4 pi (normal == nullptr: a free-space point).
  vec3 emitter_light(size_t t, const vec3& x, const vec3* normal, const EmitterNumbers& u) const;
  // At the first vertex y of a path from p with light connections on: p and 1 / (the density per
  // unit area at y of the uniform first direction), for the three-way MIS weights.
  struct FirstVertex {
    vec3 p{0};
    float inverse_pdf = 0;
  };
  // `connected`: the share of the samples that make an emitter connection (1 -
  // local_connection_share).
  vec3 emitter_part(float share, const vec3& x, const vec3* normal, const EmitterNumbers& u,
                    const FirstVertex* first = nullptr, float connected = 0) const;
  // The emitters' choice of the setting: its point density per unit area at triangle
  // `primitive` seen from `from`.
  float emitter_pdf_area(uint32_t primitive, const vec3& from) const;
  // The share of time t's samples that connect a local light (the rest connect an emitter): 1
  // with local lights alone, 0.5 with both, so that a sample pays for one connection.
  float local_connection_share(size_t t) const;
  // The connection of an emitter to p for every time in `active` (added into out[t]); `choose`:
  // its numbers' slot 2 (light_at_point).
  void emitter_connection(const vec3& p, const SampleStream& numbers, Sample2 choose, TimeMask active, vec3* out,
                          LightVertices* vertices) const;
  // Whether time t makes the emitter connection of a sample whose slot 2 is `choose`.
  bool connects_emitter(size_t t, Sample2 choose) const;
  // Time t's connection of the light's point to surface point x (normal n, BRDF brdf), a vertex
  // of a path from p: the radiance it sends from x back along the path, over the path's
  // throughput to x.
  vec3 vertex_connection(size_t t, const vec3& x, const vec3& n, const vec3& brdf, const LightVertices& vertices) const;
  // Whether surface point y (a front face) faces p and is the first surface p sees towards it,
  // along a direction the validity rule keeps; its distance from p and the cosine at y.
  bool sees_first(const vec3& p, const SurfaceHit& y, float& distance, float& cos_p) const;
  vec3 sky_part(size_t t, const vec3& x, const vec3* normal, const EmitterNumbers& u) const;
  // Whether the validity rule keeps direction d at free-space point p, d known to reach a light
  // unoccluded (light_at_point).
  bool kept_at_point(const vec3& p, const vec3& d) const;
  // The connection of time t's local lights to p (its numbers from `stream`'s first two pairs),
  // and the probability with which it picks light `index` at p.
  vec3 connection(size_t t, const vec3& p, const SampleStream& stream, LightVertices* vertices) const;
  float connection_probability(const LocalLights& lights, const vec3& p, size_t index) const;
  // Density per unit area at y (normal n, front face, at distance `to_p` from p along which the
  // cosine at y is cos_p) with which the path tracer makes the path p -> y -> light `index`: a
  // uniform first direction, then the vertex's pick of that light.
  float path_area_pdf(const LocalLights& lights, const vec3& x, const vec3& n, size_t index, float cos_p,
                      float to_p) const;

  const Scene& scene_;
  BakeSettings settings_;
  EmissiveTriangles emitters_;
  bool sample_emitters_ = false;
  bool connect_local_ = false, connect_emitters_ = false;
  int connected_vertices_ = 0;
  std::vector<TimeLights> times_;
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
