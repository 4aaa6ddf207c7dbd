// lights.h: the sky, the sun and local lights of one time of day, in evaluable form.
#pragma once

#include "bake/job.h"
#include "util/math.h"

#include <vector>

namespace bakefarm {

// Radiance arriving from the sky along a direction (unit, pointing away from the receiver).
class Sky {
 public:
  explicit Sky(const SkySpec& spec);  // loads an envmap; throws InputError naming its file
  vec3 radiance(const vec3& direction) const;
  bool black() const { return black_; }

 private:
  SkySpec spec_;
  int width_ = 0, height_ = 0;
  std::vector<vec3> texels_;  // lat-long, row 0 at the zenith, u = 0 at north, east at u = 1/4
  bool black_ = false;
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
  // Pick one light in proportion to its power; `pick_weight` is 1 / its probability.
  bool sample(const vec3& receiver, float u, LightSample& out, float& pick_weight) const;
  // All lights, for the direct term of a free-space point (few lights: evaluated exhaustively).
  LightSample evaluate(size_t index, const vec3& receiver) const;

 private:
  struct Light {
    vec3 position, direction, intensity;
    float cos_outer, cos_inner;
    bool spot;
  };
  std::vector<Light> lights_;
  std::vector<float> cdf_;
};

// The sun as a cone of directions.
struct SunSampler {
  Sun sun;
  float cos_radius = 1;
  explicit SunSampler(const Sun& s) : sun(s), cos_radius(std::cos(s.angular_radius)) {}
  vec3 sample_direction(float u0, float u1) const {
    if (sun.angular_radius <= 0) return sun.direction;
    return uniform_cone(sun.direction, cos_radius, u0, u1);
  }
};

}  // namespace bakefarm
