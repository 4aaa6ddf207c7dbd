// obj_reader.h: a Wavefront OBJ file (and its MTL) as triangles, one material per MTL entry.
#pragma once

#include "bake/mesh.h"

#include <string>

namespace bakefarm {

// Faces triangulated; a face without a material gets the default one. Throws InputError
// naming the file and the statement (v, f, material NAME).
Mesh read_obj(const std::string& path);

}  // namespace bakefarm
