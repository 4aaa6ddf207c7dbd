// gltf_reader.h: a glTF 2.0 file (.glb or .gltf) as triangles in world space, one Lambertian
// material per primitive (base colour and emission, textures averaged).
#pragma once

#include "bake/mesh.h"

#include <string>

namespace bakefarm {

// The default scene's meshes under their node transforms (every mesh once when the file has
// no scene); points and lines are skipped. Throws InputError naming the file and the field.
Mesh read_gltf(const std::string& path);

}  // namespace bakefarm
