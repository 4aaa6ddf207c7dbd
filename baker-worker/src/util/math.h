// math.h: small vector helpers on top of GLM shared by the baker.
#pragma once

#include <glm/glm.hpp>

#include <cmath>

namespace bakefarm {

using glm::vec3;
using glm::dvec3;

constexpr float kPi = 3.14159265358979323846f;
constexpr float kInvPi = 1.0f / kPi;

// std::fmax and std::fmin as glibc's x86-64 fmaxf and fminf compute them (maxss / minss: the
// second argument on a tie, the number when the other is NaN), but inlined: without
// -ffinite-math-only GCC calls libm for each, and the path loop makes millions of calls (2 %
// of a bake). Same results, so the same bytes.
inline float max_of(float a, float b) {
  return a > b ? a : (b == b ? b : a);
}
inline float min_of(float a, float b) {
  return a < b ? a : (b == b ? b : a);
}

inline float max_component(const vec3& v) {
  return max_of(v.x, max_of(v.y, v.z));
}
inline bool all_finite(const vec3& v) {
  return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}
inline float luminance(const vec3& c) {
  return 0.2126f * c.x + 0.7152f * c.y + 0.0722f * c.z;
}

// Orthonormal basis around unit n (Duff et al. 2017, branchless).
inline void make_basis(const vec3& n, vec3& t, vec3& b) {
  float sign = std::copysign(1.0f, n.z);
  float a = -1.0f / (sign + n.z);
  float bb = n.x * n.y * a;
  t = vec3(1.0f + sign * n.x * n.x * a, sign * bb, -sign * n.x);
  b = vec3(bb, sign + n.y * n.y * a, -n.y);
}

// Uniform direction on the unit sphere from u in [0,1)^2 (pdf 1 / 4pi).
inline vec3 uniform_sphere(float u0, float u1) {
  float z = 1.0f - 2.0f * u0;
  float r = std::sqrt(max_of(0.0f, 1.0f - z * z));
  float phi = 2.0f * kPi * u1;
  return vec3(r * std::cos(phi), z, r * std::sin(phi));
}

// Cosine-weighted direction about unit n (pdf cos / pi).
inline vec3 cosine_hemisphere(const vec3& n, float u0, float u1) {
  float r = std::sqrt(u0);
  float phi = 2.0f * kPi * u1;
  float x = r * std::cos(phi), y = r * std::sin(phi);
  float z = std::sqrt(max_of(0.0f, 1.0f - u0));
  vec3 t, b;
  make_basis(n, t, b);
  return glm::normalize(x * t + y * b + z * n);
}

// Uniform direction in the cone of half-angle acos(cos_max) about unit axis, whose basis
// (make_basis) is t, b: a fixed axis (the sun) keeps its basis instead of making it per sample.
inline vec3 uniform_cone(const vec3& axis, const vec3& t, const vec3& b, float cos_max, float u0, float u1) {
  float cos_t = 1.0f - u0 * (1.0f - cos_max);
  float sin_t = std::sqrt(max_of(0.0f, 1.0f - cos_t * cos_t));
  float phi = 2.0f * kPi * u1;
  return glm::normalize(sin_t * std::cos(phi) * t + sin_t * std::sin(phi) * b + cos_t * axis);
}
inline vec3 uniform_cone(const vec3& axis, float cos_max, float u0, float u1) {
  vec3 t, b;
  make_basis(axis, t, b);
  return uniform_cone(axis, t, b, cos_max, u0, u1);
}

}  // namespace bakefarm
