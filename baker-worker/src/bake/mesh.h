// mesh.h: geometry as a reader returns it, before it goes to Embree (scene.h).
#pragma once

#include "util/math.h"

#include <cstdint>
#include <vector>

namespace bakefarm {

struct Material {
  vec3 albedo{0.5f};  // mean diffuse reflectance, linear RGB
  vec3 emission{0};   // emitted radiance, W/(m^2 sr)
};

// Triangles with their materials. Front faces are counter-clockwise (glTF).
struct Mesh {
  std::vector<vec3> positions;
  std::vector<uint32_t> indices;               // 3 per triangle
  std::vector<uint32_t> material_of_triangle;  // index into `materials`, one per triangle
  std::vector<Material> materials;
};

}  // namespace bakefarm
