// scene.h: a zone's triangles in one Embree scene, with one Lambertian material per triangle.
#pragma once

#include "bake/mesh.h"
#include "util/math.h"

#include <embree3/rtcore.h>

#include <cstdint>
#include <string>
#include <vector>

namespace bakefarm {

struct SurfaceHit {
  bool hit = false;
  float t = 0;
  vec3 position{0};
  vec3 normal{0};  // unit geometric normal of the front face
  bool back_face = false;
  const Material* material = nullptr;
  uint32_t primitive = 0;  // triangle index (for per-triangle caches)
  float u = 0, v = 0;      // barycentric coordinates of the hit on that triangle
};

struct LoadStats {
  size_t triangles = 0;
  size_t degenerate_dropped = 0;
};

class Scene {
 public:
  Scene();
  ~Scene();
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;

  // Append a glTF 2.0 (.glb/.gltf) or OBJ file; throws InputError naming the file and field.
  void load_file(const std::string& path);
  // Append triangles directly (tests, generated scenes); `material` applies to all of them.
  void add_mesh(const std::vector<vec3>& positions, const std::vector<uint32_t>& indices, const Material& material,
                const std::string& source = "mesh");
  // Build the BVH; call once after all geometry is added.
  void commit();

  SurfaceHit intersect(const vec3& origin, const vec3& direction, float tmax = INFINITY) const;
  bool occluded(const vec3& origin, const vec3& direction, float tmax = INFINITY) const;
  // Whether a back face lies along the ray within [t - tolerance, t + tolerance]. Touching
  // solids have coplanar faces at the same t; which one the closest hit reports is arbitrary,
  // and this lets the inside test break the tie towards "inside".
  bool back_face_near(const vec3& origin, const vec3& direction, float t, float tolerance) const;

  size_t triangle_count() const { return normals_.size(); }
  // The corners of triangle `primitive` (after commit), as Embree stores them.
  void triangle(uint32_t primitive, vec3& a, vec3& b, vec3& c) const;
  // The material and unit front-face normal of triangle `primitive` (emitters for next-event estimation).
  const Material& material(uint32_t primitive) const { return materials_[material_ids_[primitive]]; }
  const vec3& normal(uint32_t primitive) const { return normals_[primitive]; }
  const LoadStats& stats() const { return stats_; }
  vec3 bounds_min() const { return bounds_min_; }
  vec3 bounds_max() const { return bounds_max_; }
  bool empty() const { return normals_.empty(); }
  RTCScene embree_scene() const { return scene_; }
  // Unique per Scene object in this process (caches keyed by scene never mix two scenes).
  uint64_t id() const { return id_; }
  // Distance to push a ray origin off a surface at p so it does not hit that surface again.
  float ray_epsilon(const vec3& p) const;

  // Rays traced on this thread so far (closest-hit and shadow rays), for throughput figures.
  struct RayCounts {
    uint64_t intersect = 0, occluded = 0;
    uint64_t total() const { return intersect + occluded; }
  };
  static RayCounts& thread_rays();

 private:
  void add_triangles(const Mesh& mesh, const std::string& source);

  RTCDevice device_ = nullptr;
  RTCScene scene_ = nullptr;
  bool committed_ = false;
  std::vector<vec3> normals_;           // per triangle
  std::vector<uint32_t> material_ids_;  // per triangle
  std::vector<Material> materials_;
  std::vector<vec3> vertices_;             // all triangles, 3 per triangle (one Embree geometry)
  const vec3* stored_vertices_ = nullptr;  // Embree's vertex buffer of that geometry (after commit)
  LoadStats stats_;
  vec3 bounds_min_{INFINITY}, bounds_max_{-INFINITY};
  float scene_scale_ = 1;
  uint64_t id_ = 0;
};

}  // namespace bakefarm
