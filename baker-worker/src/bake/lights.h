// lights.h: the sky, the sun and local lights of one time of day, in evaluable form.
#pragma once

#include "bake/job.h"
#include "bake/samplers.h"
#include "bake/scene.h"
#include "util/math.h"

#include <cstdint>
#include <vector>

namespace bakefarm {

// Multiple importance sampling, power heuristic (Veach 1997): the weight of a sample drawn with
// density `pdf` when `other` could have drawn it too (both per steradian).
inline float power_heuristic(float pdf, float other) {
  if (!(pdf > 0)) return 0.0f;
  if (!std::isfinite(pdf)) return 1.0f;
  const float a = pdf * pdf, b = other * other;
  return a / (a + b);
}

// A direction chosen by next-event estimation of the sky or of an emitter, seen from a receiver.
struct EmitterDirection {
  vec3 direction{0};  // unit, from the receiver
  float distance = INFINITY;
  vec3 radiance{0};        // arriving along it (before visibility)
  float pdf = 0;           // per steradian at the receiver
  uint32_t primitive = 0;  // an emitter's triangle
};

// Radiance arriving from the sky along a direction (unit, pointing away from the receiver).
// An envmap sky can also be importance sampled: a piecewise-constant density over its texels, in
// proportion to their luminance (the brightest of each texel's 3 x 3 neighbourhood, so the
// bilinear lookup's spill into dark texels is covered) times their solid angle.
class Sky {
 public:
  explicit Sky(const SkySpec& spec);  // loads an envmap; throws InputError naming its file
  vec3 radiance(const vec3& direction) const;
  bool black() const { return black_; }
  // Mean luminance of the radiance over the sphere (for weighing the sky against emitters).
  float mean_luminance() const;

  // Whether sample() is available (an envmap sky that is not black); analytic skies are smooth
  // and cosine-weighted bounces find them well.
  bool can_sample() const { return !marginal_.empty(); }
  // A direction with density pdf() (per steradian) and the radiance along it.
  EmitterDirection sample(Sample2 u) const;
  float pdf(const vec3& direction) const;

 private:
  void build_distribution();
  float texel_solid_angle(int row) const;
  void lat_long(const vec3& d, float& u, float& v) const;

  SkySpec spec_;
  int width_ = 0, height_ = 0;
  std::vector<vec3> texels_;  // lat-long, row 0 at the zenith, u = 0 at north, east at u = 1/4
  bool black_ = false;
  // Sampling: cumulative row weights (height_ + 1, from 0 to 1) and, per row, cumulative
  // texel weights (width_ + 1 each, from 0 to 1); the probability of each texel.
  std::vector<double> marginal_, conditional_;
  std::vector<float> texel_probability_;
};

// The emissive triangles of a scene for next-event estimation: one chosen in proportion to its
// power (area x luminance of its emitted radiance, by inverting a cumulative distribution with a
// stratified number), then a uniform point on it. Only front faces emit.
class EmissiveTriangles {
 public:
  explicit EmissiveTriangles(const Scene& scene);
  bool empty() const { return primitives_.empty(); }
  size_t size() const { return primitives_.size(); }
  // Emitted power (luminance, W): pi x area x luminance summed over the triangles.
  double power() const { return power_; }
  // A point on an emitter seen from `receiver`: direction, distance, radiance (0 when the
  // receiver is behind the emitting face) and the density per steradian.
  EmitterDirection sample(const vec3& receiver, Sample2 pick, Sample2 point) const;
  // Density per unit area with which sample() chooses a point of triangle `primitive` (0 for a
  // triangle that does not emit).
  float pdf_area(uint32_t primitive) const;

  // The same choice by the receiver's distance (settings.emitters_by_contribution): at night a
  // zone's signs are most of the light at the points near them, and chosen by power over the
  // whole zone the sign beside a vertex is picked at one vertex in tens and then weighted tens
  // of times. The emitters are grouped into clusters (the triangles whose centroids share a
  // cell of kClusterCell metres); a cluster is chosen in proportion to its power over its
  // squared distance from the receiver (at least its own radius squared, so that the choice is
  // bounded), then a triangle within it by power, then a uniform point. Every emitter keeps a
  // positive probability, so the estimate stays unbiased.
  EmitterDirection sample_near(const vec3& receiver, Sample2 pick, Sample2 point) const;
  float pdf_area_near(uint32_t primitive, const vec3& receiver) const;
  // A point on an emitter chosen as sample_near (or as sample(), by power, with `near` false),
  // whatever side the receiver is on: the light connections' start (integrators.h).
  struct EmitterPoint {
    vec3 position{0}, normal{0}, radiance{0};
    float pdf_area = 0;
    uint32_t primitive = 0;
  };
  EmitterPoint point(const vec3& receiver, Sample2 pick, Sample2 point, bool near) const;
  size_t clusters() const { return clusters_.size(); }
  static constexpr float kClusterCell = 4.0f;
  // The same as a density per steradian seen from a receiver at `distance`, where the direction
  // towards the emitter makes cosine `cos_emitter` with its normal.
  static float to_solid_angle(float pdf_area, float distance, float cos_emitter) {
    return cos_emitter > 0 ? pdf_area * distance * distance / cos_emitter : 0.0f;
  }

 private:
  struct Cluster {
    std::vector<uint32_t> members;  // entries of primitives_
    std::vector<double> cdf;        // members.size() + 1, from 0 to 1
  };
  void build_clusters(const std::vector<double>& power);
  // Every cluster's weight seen from the receiver into `weights` (clusters() entries); their sum.
  float cluster_weights(const vec3& receiver, float* weights) const;
  // A point on entry i of primitives_, seen from the receiver, with density pdf_area per unit area.
  EmitterDirection point_on(size_t i, const vec3& receiver, Sample2 point, float pdf_area) const;
  // The entry of primitives_ sample() / sample_near() chooses with `pick`, and its density per
  // unit area.
  size_t choose_by_power(Sample2 pick, float& pdf_area) const;
  size_t choose_near(const vec3& receiver, Sample2 pick, float& pdf_area) const;
  // The entry of primitives_ of triangle `primitive`, or size() for one that does not emit.
  size_t entry(uint32_t primitive) const;
  vec3 uniform_point(size_t i, Sample2 point) const;

  const Scene& scene_;
  std::vector<uint32_t> primitives_;  // sorted
  std::vector<double> cdf_;           // size() + 1, from 0 to 1
  std::vector<float> pdf_area_;       // per entry of primitives_
  double power_ = 0;
  std::vector<Cluster> clusters_;
  // The clusters' bounding-box centres, half-diagonals^2 (at least 1 cm^2) and power, as arrays of
  // floats (the weights vectorise).
  std::vector<float> centre_x_, centre_y_, centre_z_, radius2_, cluster_power_;
  std::vector<uint32_t> cluster_of_;    // per entry of primitives_
  std::vector<float> luminance_share_;  // per entry: its luminance over its cluster's power
};

// A point or spot light seen from a receiver: where to aim a shadow ray and what arrives.
struct LightSample {
  vec3 direction{0};  // unit, from receiver to light
  float distance = 0;
  vec3 irradiance{0};  // W/m^2 on a surface facing the light (intensity / distance^2)
};

class LocalLights {
 public:
  explicit LocalLights(const LightingSpec& spec);
  bool empty() const { return lights_.empty(); }
  size_t size() const { return lights_.size(); }
  // Pick one light in proportion to its power; `pick_weight` is 1 / its probability, `index`
  // (when given) which light.
  bool sample(const vec3& receiver, float u, LightSample& out, float& pick_weight, size_t* index = nullptr) const;
  // The probability with which sample() picks light `index`.
  float pick_probability(size_t index) const;
  // All lights, for the direct term of a free-space point (few lights: evaluated exhaustively).
  LightSample evaluate(size_t index, const vec3& receiver) const;

  // Light leaving a light (light connections, integrators.h): a direction drawn with density
  // `pdf` per steradian, uniform over a point light's sphere or a spot's outer cone, and the
  // intensity along it (W/sr, the spot's falloff applied).
  struct Emission {
    vec3 direction{0};
    float pdf = 0;
    vec3 intensity{0};
  };
  Emission emit(size_t index, Sample2 u) const;
  // The density per steradian with which emit() draws `direction` (unit, away from the light).
  float emission_pdf(size_t index, const vec3& direction) const;
  const vec3& position(size_t index) const { return lights_[index].position; }
  // Luminance of the intensity times the solid angle it radiates into (W, up to a constant).
  float power(size_t index) const;

 private:
  struct Light {
    vec3 position, direction, intensity;
    float cos_outer, cos_inner;
    bool spot;
  };
  static float falloff(const Light& l, float cos_axis);
  std::vector<Light> lights_;
  std::vector<float> cdf_;
};

// The sun as a cone of directions.
struct SunSampler {
  Sun sun;
  float cos_radius = 1;
  vec3 tangent{0}, bitangent{0};  // make_basis of the direction, made once
  explicit SunSampler(const Sun& s) : sun(s), cos_radius(std::cos(s.angular_radius)) {
    make_basis(sun.direction, tangent, bitangent);
  }
  vec3 sample_direction(float u0, float u1) const {
    if (sun.angular_radius <= 0) return sun.direction;
    return uniform_cone(sun.direction, tangent, bitangent, cos_radius, u0, u1);
  }
};

}  // namespace bakefarm
