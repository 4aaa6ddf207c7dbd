// radiance_cache.h: the two-pass estimator's cache of surface radiance for one time of day.
//
// Every triangle is cut into a barycentric grid of sub-triangles about `cell` * 2^lod metres a
// side, where lod grows with the hit distance (far surfaces get coarser cells); a
// cell's entry is the outgoing radiance of the free part of that sub-triangle, path traced with
// `samples` stratified points in it (emission + sun and local lights + sky + all bounces, as the
// baker's path tracer computes at a path vertex). Points inside solid geometry (the ray along
// the normal first meets a back face: ground running under a building) are left out, so walls
// do not darken the ground next to them. An entry is computed the first time any ray hits its
// cell, and its value is a function of (seed, triangle, cell) only: which thread computes it
// first, or in which job, cannot change a bit. A sample of A(p) then costs one ray plus a
// lookup instead of a path (docs/architecture.md, "Estimators").
#pragma once

#include "bake/integrators.h"
#include "bake/job.h"
#include "bake/lights.h"
#include "bake/scene.h"

#include <tbb/concurrent_hash_map.h>

#include <memory>

namespace bakefarm {

class RadianceCache {
 public:
  RadianceCache(const Scene& scene, const LightingSpec& lighting, const BakeSettings& settings, double cell,
                uint64_t seed);
  // Outgoing radiance (towards any direction: Lambertian) at a front-face hit.
  vec3 lookup(const SurfaceHit& hit) const;
  size_t entries() const { return map_.size(); }
  double cell() const { return cell_; }

  // Cell of a hit: triangle, grid resolution and index of the sub-triangle (for tests).
  static uint64_t cell_key(uint32_t primitive, int lod, int k, float u, float v);
  int grid_resolution(uint32_t primitive, int lod) const;
  // Cell level for a hit at distance t: cells are cell * 2^lod wide.
  int lod(float t) const;

 private:
  vec3 compute(const SurfaceHit& hit, uint64_t key, int k, int level) const;

  const Scene& scene_;
  Sky sky_;
  BakeSettings settings_;
  IrradianceIntegrator integrator_;
  double cell_;
  int samples_;
  uint64_t seed_;
  mutable tbb::concurrent_hash_map<uint64_t, vec3> map_;
};

// The cache for (scene, lighting, settings), kept across the jobs of one process: jobs of the
// same zone and time of day share it (its entries do not depend on which job made them).
std::shared_ptr<const RadianceCache> shared_radiance_cache(const Scene& scene, const Job& job);

}  // namespace bakefarm
