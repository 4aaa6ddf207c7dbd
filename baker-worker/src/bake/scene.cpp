// scene.cpp: the Embree scene: triangles from the readers (gltf_reader, obj_reader) or from
// code, one BVH, closest-hit / shadow / back-face rays.
#include "bake/scene.h"

#include "bake/gltf_reader.h"
#include "bake/obj_reader.h"
#include "util/check.h"
#include "util/paths.h"

#include <atomic>
#include <cstring>
#include <filesystem>

namespace bakefarm {
namespace {

// An intersect context that also knows the scene's face normals, for the back-face filter.
struct BackFaceContext {
  RTCIntersectContext base;
  const vec3* normals;
};

// Accepts only hits on back faces (the ray and the front normal point the same way).
void keep_back_faces(const RTCFilterFunctionNArguments* args) {
  const auto* context = reinterpret_cast<const BackFaceContext*>(args->context);
  for (unsigned i = 0; i < args->N; ++i) {
    if (args->valid[i] != -1) continue;
    vec3 d(RTCRayN_dir_x(args->ray, args->N, i), RTCRayN_dir_y(args->ray, args->N, i),
           RTCRayN_dir_z(args->ray, args->N, i));
    const vec3& n = context->normals[RTCHitN_primID(args->hit, args->N, i)];
    if (glm::dot(d, n) <= 0.0f) args->valid[i] = 0;
  }
}

void embree_error(void*, RTCError code, const char* message) {
  std::fprintf(stderr, "embree error %d: %s\n", static_cast<int>(code), message ? message : "");
}

}  // namespace

Scene::Scene() {
  static std::atomic<uint64_t> next_id{1};
  id_ = next_id++;
  device_ = rtcNewDevice(nullptr);
  CHECK(device_ != nullptr);
  rtcSetDeviceErrorFunction(device_, embree_error, nullptr);
  scene_ = rtcNewScene(device_);
  // Robust mode: rays through shared edges of adjacent triangles must not slip through cracks.
  rtcSetSceneFlags(scene_, RTC_SCENE_FLAG_ROBUST | RTC_SCENE_FLAG_CONTEXT_FILTER_FUNCTION);
  rtcSetSceneBuildQuality(scene_, RTC_BUILD_QUALITY_HIGH);
}

Scene::~Scene() {
  if (scene_) rtcReleaseScene(scene_);
  if (device_) rtcReleaseDevice(device_);
}

Scene::RayCounts& Scene::thread_rays() {
  thread_local RayCounts counts;
  return counts;
}

void Scene::load_file(const std::string& path) {
  if (!std::filesystem::exists(path)) throw InputError(path, "", "file not found");
  if (has_extension(path, ".glb") || has_extension(path, ".gltf")) add_triangles(read_gltf(path), path);
  else if (has_extension(path, ".obj")) add_triangles(read_obj(path), path);
  else throw InputError(path, "", "unsupported geometry format (use .glb, .gltf or .obj)");
}

void Scene::add_mesh(const std::vector<vec3>& positions, const std::vector<uint32_t>& indices, const Material& material,
                     const std::string& source) {
  Mesh mesh;
  mesh.positions = positions;
  mesh.indices = indices;
  mesh.material_of_triangle.assign(indices.size() / 3, 0);
  for (size_t i = 0; i < positions.size(); ++i)
    if (!all_finite(positions[i]))
      throw InputError(source, "positions", "vertex " + std::to_string(i) + " is not finite (NaN or Inf)");
  mesh.materials = {material};
  add_triangles(mesh, source);
}

void Scene::add_triangles(const Mesh& mesh, const std::string& source) {
  CHECK(!committed_);
  CHECK(mesh.indices.size() % 3 == 0);
  CHECK(mesh.material_of_triangle.size() == mesh.indices.size() / 3);
  (void)source;
  const uint32_t material_base = static_cast<uint32_t>(materials_.size());
  materials_.insert(materials_.end(), mesh.materials.begin(), mesh.materials.end());
  for (size_t t = 0; t < mesh.material_of_triangle.size(); ++t) {
    vec3 a = mesh.positions[mesh.indices[3 * t]];
    vec3 b = mesh.positions[mesh.indices[3 * t + 1]];
    vec3 c = mesh.positions[mesh.indices[3 * t + 2]];
    vec3 n = glm::cross(b - a, c - a);
    float len = glm::length(n);
    float scale = std::fmax(glm::length(b - a), std::fmax(glm::length(c - a), glm::length(c - b)));
    // Zero-area and needle triangles have no usable normal; they cannot hide anything either.
    if (!(len > 1e-7f * scale * scale) || !std::isfinite(len)) {
      ++stats_.degenerate_dropped;
      continue;
    }
    vertices_.insert(vertices_.end(), {a, b, c});
    normals_.push_back(n / len);
    material_ids_.push_back(material_base + mesh.material_of_triangle[t]);
    bounds_min_ = glm::min(bounds_min_, glm::min(a, glm::min(b, c)));
    bounds_max_ = glm::max(bounds_max_, glm::max(a, glm::max(b, c)));
  }
  stats_.triangles = normals_.size();
}

void Scene::commit() {
  CHECK(!committed_);
  committed_ = true;
  if (!normals_.empty()) {
    RTCGeometry geom = rtcNewGeometry(device_, RTC_GEOMETRY_TYPE_TRIANGLE);
    const size_t count = normals_.size();
    float* vb = static_cast<float*>(
        rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, sizeof(vec3), vertices_.size()));
    std::memcpy(vb, vertices_.data(), vertices_.size() * sizeof(vec3));
    unsigned* ib = static_cast<unsigned*>(
        rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), count));
    for (size_t i = 0; i < 3 * count; ++i) ib[i] = static_cast<unsigned>(i);
    rtcCommitGeometry(geom);
    stored_vertices_ = reinterpret_cast<const vec3*>(vb);  // triangle() reads Embree's copy
    rtcAttachGeometry(scene_, geom);
    rtcReleaseGeometry(geom);
    float extent = std::fmax(max_component(glm::abs(bounds_min_)), max_component(glm::abs(bounds_max_)));
    scene_scale_ = std::fmax(1.0f, extent);
  }
  rtcCommitScene(scene_);
  vertices_.clear();
  vertices_.shrink_to_fit();  // Embree holds its own copy now
}

float Scene::ray_epsilon(const vec3& p) const {
  // Float spacing at the larger of the point and the scene extent, with a wide safety factor.
  float m = max_of(max_component(glm::abs(p)), scene_scale_);
  return 1e-4f + 4e-6f * m;
}

SurfaceHit Scene::intersect(const vec3& origin, const vec3& direction, float tmax) const {
  SurfaceHit result;
  ++thread_rays().intersect;
  if (normals_.empty()) return result;
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRayHit rh;
  rh.ray.org_x = origin.x;
  rh.ray.org_y = origin.y;
  rh.ray.org_z = origin.z;
  rh.ray.dir_x = direction.x;
  rh.ray.dir_y = direction.y;
  rh.ray.dir_z = direction.z;
  rh.ray.tnear = 0.0f;
  rh.ray.tfar = tmax;
  rh.ray.mask = 0xFFFFFFFFu;
  rh.ray.flags = 0;
  rh.ray.time = 0.0f;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(scene_, &context, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return result;
  result.hit = true;
  result.t = rh.ray.tfar;
  result.position = origin + direction * rh.ray.tfar;
  result.normal = normals_[rh.hit.primID];
  result.back_face = glm::dot(direction, result.normal) > 0.0f;
  result.material = &materials_[material_ids_[rh.hit.primID]];
  result.primitive = rh.hit.primID;
  result.u = rh.hit.u;
  result.v = rh.hit.v;
  return result;
}

bool Scene::occluded(const vec3& origin, const vec3& direction, float tmax) const {
  ++thread_rays().occluded;
  if (normals_.empty()) return false;
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  RTCRay ray;
  ray.org_x = origin.x;
  ray.org_y = origin.y;
  ray.org_z = origin.z;
  ray.dir_x = direction.x;
  ray.dir_y = direction.y;
  ray.dir_z = direction.z;
  ray.tnear = 0.0f;
  ray.tfar = tmax;
  ray.mask = 0xFFFFFFFFu;
  ray.flags = 0;
  ray.time = 0.0f;
  rtcOccluded1(scene_, &context, &ray);
  return ray.tfar < 0.0f;  // Embree sets tfar to -inf on a hit
}

bool Scene::back_face_near(const vec3& origin, const vec3& direction, float t, float tolerance) const {
  ++thread_rays().occluded;
  if (normals_.empty()) return false;
  BackFaceContext context;
  rtcInitIntersectContext(&context.base);
  context.base.filter = keep_back_faces;
  context.normals = normals_.data();
  RTCRay ray;
  ray.org_x = origin.x;
  ray.org_y = origin.y;
  ray.org_z = origin.z;
  ray.dir_x = direction.x;
  ray.dir_y = direction.y;
  ray.dir_z = direction.z;
  ray.tnear = max_of(0.0f, t - tolerance);
  ray.tfar = t + tolerance;
  ray.mask = 0xFFFFFFFFu;
  ray.flags = 0;
  ray.time = 0.0f;
  rtcOccluded1(scene_, &context.base, &ray);
  return ray.tfar < 0.0f;
}

void Scene::triangle(uint32_t primitive, vec3& a, vec3& b, vec3& c) const {
  CHECK(committed_ && primitive < normals_.size());
  const vec3* v = stored_vertices_;
  a = v[3 * primitive];
  b = v[3 * primitive + 1];
  c = v[3 * primitive + 2];
}

}  // namespace bakefarm
