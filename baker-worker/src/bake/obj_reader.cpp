// obj_reader.cpp: Wavefront OBJ (+ MTL) through tinyobjloader into a Mesh: faces triangulated,
// Kd as the albedo, Ke as the emission; errors name the file and the statement (v, f, material).
#include "bake/obj_reader.h"

#include "util/check.h"

#include <tiny_obj_loader.h>

#include <filesystem>

namespace bakefarm {

Mesh read_obj(const std::string& path) {
  tinyobj::ObjReaderConfig config;
  config.triangulate = true;
  config.mtl_search_path = std::filesystem::path(path).parent_path().string();
  tinyobj::ObjReader reader;
  if (!reader.ParseFromFile(path, config)) {
    std::string why = reader.Error();
    for (char& c : why)
      if (c == '\n') c = ' ';
    throw InputError(path, "", "malformed OBJ: " + why);
  }
  const auto& attrib = reader.GetAttrib();
  Mesh mesh;
  std::vector<Material>& materials = mesh.materials;
  for (const auto& m : reader.GetMaterials()) {
    Material mat;
    mat.albedo = glm::min(vec3(m.diffuse[0], m.diffuse[1], m.diffuse[2]), vec3(0.999f));
    mat.emission = vec3(m.emission[0], m.emission[1], m.emission[2]);
    if (!all_finite(mat.albedo) || !all_finite(mat.emission))
      throw InputError(path, "material " + m.name, "Kd and Ke must be finite");
    materials.push_back(mat);
  }
  const uint32_t default_material = static_cast<uint32_t>(materials.size());
  materials.push_back(Material{});
  for (size_t v = 0; v + 2 < attrib.vertices.size(); v += 3) {
    vec3 p(attrib.vertices[v], attrib.vertices[v + 1], attrib.vertices[v + 2]);
    if (!all_finite(p))
      throw InputError(path, "v", "vertex " + std::to_string(v / 3 + 1) + " is not finite (NaN or Inf)");
    mesh.positions.push_back(p);
  }
  for (const auto& shape : reader.GetShapes()) {
    const auto& ids = shape.mesh.material_ids;
    for (size_t f = 0; f < shape.mesh.num_face_vertices.size(); ++f) {
      if (shape.mesh.num_face_vertices[f] != 3) continue;
      for (int k = 0; k < 3; ++k) {
        int vi = shape.mesh.indices[3 * f + k].vertex_index;
        if (vi < 0 || vi >= static_cast<int>(mesh.positions.size()))
          throw InputError(path, "f", "face index out of range in shape '" + shape.name + "'");
        mesh.indices.push_back(static_cast<uint32_t>(vi));
      }
      int mid = f < ids.size() ? ids[f] : -1;
      mesh.material_of_triangle.push_back(
          mid >= 0 && mid < static_cast<int>(default_material) ? static_cast<uint32_t>(mid) : default_material);
    }
  }
  return mesh;
}

}  // namespace bakefarm
