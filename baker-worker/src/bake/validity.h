// validity.h: which samples start in free space, and which texels are inside geometry.
//
// The first surface a sample's ray meets tells whether the sample started inside a solid: a
// back face (or a front face with a coplanar back face at the same distance, where two solids
// touch) is seen only from inside. Three sample rules (docs/job-format.md, "Validity"):
//   paired     the default: samples come in antithetic pairs, w and -w from the same point; the
//              pair is dropped when either ray first meets a back face. That is the two-sided rule
//              below, but each ray is a sample's own first ray, so validity costs no extra ray.
//   two_sided  the rule before: each sample traces w and a probe along -w and is dropped when
//              either first meets a back face (the probe is one more closest-hit ray a sample).
//   w_only     the reference renderer's rule: dropped only when w first meets a back face.
// Looking both ways catches terrain that runs through a building's interior (w hits the floor's
// front face, -w the roof's back face) and open shells standing on the ground.
//
// On top of the sample rule, a texel whose sample directions meet back faces first in more than
// `max_backface_fraction` of its samples is declared inside (invalid, filled from neighbours):
// the texel rule of Unreal's volumetric lightmaps, for open shells whose inside the sample rule
// would keep.
#pragma once

#include "bake/scene.h"

namespace bakefarm {

enum class ValidityRule { kPaired, kTwoSided, kWOnly };

// The nearest surface along the ray shows its inside: a back face, or a front face with a
// coplanar back face at the same distance (two solids touching there).
inline bool meets_inside(const Scene& scene, const vec3& p, const vec3& w, const SurfaceHit& hit) {
  if (!hit.hit) return false;
  if (hit.back_face) return true;
  return scene.back_face_near(p, w, hit.t, scene.ray_epsilon(hit.position));
}

}  // namespace bakefarm
