// path_densities.h: densities and tests the path tracer (integrators.cpp) and its light
// connections (light_connections.cpp) share. Internal to the integrators.
#pragma once

#include "bake/scene.h"
#include "util/math.h"

#include <cmath>

namespace bakefarm {
namespace paths {

// The density per unit area at a surface point, at `distance` from p whose direction to p makes
// cosine `cos_p` with its normal, of the uniform first direction from p.
inline float first_segment_area_pdf(float cos_p, float distance) {
  return (0.25f * kInvPi) * cos_p / (distance * distance);
}

// The power heuristic's weight of the strategy of density a among three (any common measure; in
// double: densities per unit area near an emitter's edge reach 1e20).
inline float three_way(double a, double b, double c) {
  if (!(a > 0)) return 0.0f;
  if (!std::isfinite(a)) return 1.0f;
  return static_cast<float>(a * a / (a * a + b * b + c * c));
}

// The nearest surface along the ray shows its inside: a back face, or a front face with a
// coplanar back face at the same distance (two solids touching there).
inline bool sees_inside(const Scene& scene, const vec3& p, const vec3& w, const SurfaceHit& hit) {
  if (!hit.hit) return false;
  if (hit.back_face) return true;
  return scene.back_face_near(p, w, hit.t, scene.ray_epsilon(hit.position));
}
}  // namespace paths
}  // namespace bakefarm
