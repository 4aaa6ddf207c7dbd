// gltf_reader.cpp: glTF 2.0 (.glb / .gltf) through tinygltf into a Mesh. Every index the file
// holds is checked before use, and every error names the file and the field (nodes[3].mesh).
#include "bake/gltf_reader.h"

#include "util/check.h"
#include "util/paths.h"

#include <tiny_gltf.h>

#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/gtc/type_ptr.hpp>

#include <cstring>

namespace bakefarm {
namespace {

float srgb_to_linear(float c) {
  return c <= 0.04045f ? c / 12.92f : std::pow((c + 0.055f) / 1.055f, 2.4f);
}

class GltfReader {
 public:
  GltfReader(const tinygltf::Model& model, const std::string& path) : model_(model), path_(path) {}

  [[noreturn]] void fail(const std::string& field, const std::string& why) const {
    throw InputError(path_, field, why);
  }

  // Mean linear colour of an sRGB texture (one albedo per material is enough for bounce light).
  vec3 texture_mean(int texture_index, const std::string& field) const {
    if (texture_index < 0) return vec3(1);
    if (texture_index >= static_cast<int>(model_.textures.size())) fail(field, "no such texture");
    int source = model_.textures[texture_index].source;
    if (source < 0 || source >= static_cast<int>(model_.images.size())) fail(field, "texture has no image");
    const tinygltf::Image& img = model_.images[source];
    if (img.image.empty() || img.width <= 0 || img.height <= 0 || img.component < 3) return vec3(1);
    const size_t texels = static_cast<size_t>(img.width) * img.height;
    dvec3 sum(0);
    const bool sixteen = img.bits == 16;
    for (size_t i = 0; i < texels; ++i) {
      for (int c = 0; c < 3; ++c) {
        size_t at = i * img.component + c;
        float v = sixteen ? reinterpret_cast<const uint16_t*>(img.image.data())[at] / 65535.0f : img.image[at] / 255.0f;
        sum[c] += srgb_to_linear(v);
      }
    }
    return vec3(sum / static_cast<double>(texels));
  }

  Material material(int index) const {
    Material m;
    if (index < 0) return m;
    if (index >= static_cast<int>(model_.materials.size())) fail("materials", "index out of range");
    const tinygltf::Material& mat = model_.materials[index];
    const std::string field = "materials[" + std::to_string(index) + "]";
    const auto& pbr = mat.pbrMetallicRoughness;
    vec3 base(1);
    for (int c = 0; c < 3 && c < static_cast<int>(pbr.baseColorFactor.size()); ++c)
      base[c] = static_cast<float>(pbr.baseColorFactor[c]);
    base *= texture_mean(pbr.baseColorTexture.index, field + ".baseColorTexture");
    if (!all_finite(base) || base.x < 0 || base.y < 0 || base.z < 0)
      fail(field + ".baseColorFactor", "must be finite and non-negative");
    // An albedo of 1 would make a closed room's light diverge.
    m.albedo = glm::min(base, vec3(0.999f));
    vec3 emissive(0);
    for (int c = 0; c < 3 && c < static_cast<int>(mat.emissiveFactor.size()); ++c)
      emissive[c] = static_cast<float>(mat.emissiveFactor[c]);
    emissive *= texture_mean(mat.emissiveTexture.index, field + ".emissiveTexture");
    auto strength = mat.extensions.find("KHR_materials_emissive_strength");
    if (strength != mat.extensions.end() && strength->second.Has("emissiveStrength"))
      emissive *= static_cast<float>(strength->second.Get("emissiveStrength").GetNumberAsDouble());
    if (!all_finite(emissive) || emissive.x < 0 || emissive.y < 0 || emissive.z < 0)
      fail(field + ".emissiveFactor", "must be finite and non-negative");
    m.emission = emissive;
    return m;
  }

  // An index from the file is checked before use: a bad one is the file's error, not ours.
  const tinygltf::Accessor& accessor(int index, const std::string& field) const {
    if (index < 0 || index >= static_cast<int>(model_.accessors.size()))
      fail(field, "accessor index " + std::to_string(index) + " out of range");
    return model_.accessors[index];
  }

  // Bytes of accessor `index` with its stride, after bounds checks.
  const unsigned char* accessor_data(int index, const std::string& field, size_t element_size, size_t& count,
                                     size_t& stride) const {
    if (index < 0 || index >= static_cast<int>(model_.accessors.size())) fail(field, "accessor index out of range");
    const tinygltf::Accessor& acc = model_.accessors[index];
    if (acc.sparse.isSparse) fail(field, "sparse accessors are not supported");
    if (acc.bufferView < 0 || acc.bufferView >= static_cast<int>(model_.bufferViews.size()))
      fail(field, "accessor has no buffer view");
    const tinygltf::BufferView& view = model_.bufferViews[acc.bufferView];
    if (view.buffer < 0 || view.buffer >= static_cast<int>(model_.buffers.size()))
      fail(field, "buffer view has no buffer");
    const tinygltf::Buffer& buffer = model_.buffers[view.buffer];
    count = acc.count;
    stride = view.byteStride ? view.byteStride : element_size;
    size_t start = view.byteOffset + acc.byteOffset;
    size_t end = count ? start + (count - 1) * stride + element_size : start;
    if (end > view.byteOffset + view.byteLength || end > buffer.data.size())
      fail(field, "accessor reaches past the end of its buffer");
    return buffer.data.data() + start;
  }

  void primitive(const tinygltf::Primitive& prim, const glm::mat4& transform, const std::string& field, Mesh& mesh,
                 std::vector<Material>& materials) {
    int mode = prim.mode < 0 ? TINYGLTF_MODE_TRIANGLES : prim.mode;
    if (mode == TINYGLTF_MODE_POINTS || mode == TINYGLTF_MODE_LINE || mode == TINYGLTF_MODE_LINE_LOOP ||
        mode == TINYGLTF_MODE_LINE_STRIP)
      return;  // points and lines cast no shadow
    auto pos_it = prim.attributes.find("POSITION");
    if (pos_it == prim.attributes.end()) fail(field + ".attributes.POSITION", "missing");
    const std::string pos_field = field + ".attributes.POSITION";
    const tinygltf::Accessor& pos_acc = accessor(pos_it->second, pos_field);
    if (pos_acc.componentType != TINYGLTF_COMPONENT_TYPE_FLOAT || pos_acc.type != TINYGLTF_TYPE_VEC3)
      fail(pos_field, "must be a float VEC3 accessor");
    size_t vcount = 0, vstride = 0;
    const unsigned char* vdata = accessor_data(pos_it->second, pos_field, 12, vcount, vstride);

    std::vector<uint32_t> idx;
    if (prim.indices >= 0) {
      const tinygltf::Accessor& ia = accessor(prim.indices, field + ".indices");
      size_t size = ia.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE    ? 1
                    : ia.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT ? 2
                    : ia.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT   ? 4
                                                                                 : 0;
      if (!size || ia.type != TINYGLTF_TYPE_SCALAR)
        fail(field + ".indices", "must be unsigned byte, short or int scalars");
      size_t icount = 0, istride = 0;
      const unsigned char* idata = accessor_data(prim.indices, field + ".indices", size, icount, istride);
      idx.resize(icount);
      for (size_t i = 0; i < icount; ++i) {
        const unsigned char* p = idata + i * istride;
        // memcpy: a file's offsets need not be aligned, and a misaligned load is undefined
        uint32_t v = *p;
        if (size == 2) {
          uint16_t v16;
          std::memcpy(&v16, p, 2);
          v = v16;
        } else if (size == 4) {
          std::memcpy(&v, p, 4);
        }
        if (v >= vcount)
          fail(field + ".indices", "index " + std::to_string(v) + " at " + std::to_string(i) + " is past the " +
                                       std::to_string(vcount) + " vertices");
        idx[i] = v;
      }
    } else {
      idx.resize(vcount);
      for (size_t i = 0; i < vcount; ++i) idx[i] = static_cast<uint32_t>(i);
    }
    std::vector<uint32_t> tris;
    if (mode == TINYGLTF_MODE_TRIANGLES) {
      tris.assign(idx.begin(), idx.end() - idx.size() % 3);
    } else if (mode == TINYGLTF_MODE_TRIANGLE_STRIP) {
      for (size_t i = 2; i < idx.size(); ++i) {
        bool odd = i & 1;
        tris.insert(tris.end(), {idx[i - 2 + odd], idx[i - 1 - odd], idx[i]});
      }
    } else if (mode == TINYGLTF_MODE_TRIANGLE_FAN) {
      for (size_t i = 2; i < idx.size(); ++i) tris.insert(tris.end(), {idx[0], idx[i - 1], idx[i]});
    } else {
      fail(field + ".mode", "unknown primitive mode " + std::to_string(mode));
    }

    // A mirroring transform turns counter-clockwise into clockwise.
    const bool flip = glm::determinant(glm::mat3(transform)) < 0;
    uint32_t base = static_cast<uint32_t>(mesh.positions.size());
    for (size_t i = 0; i < vcount; ++i) {
      float xyz[3];
      std::memcpy(xyz, vdata + i * vstride, 12);
      vec3 p(xyz[0], xyz[1], xyz[2]);
      if (!all_finite(p)) fail(pos_field, "vertex " + std::to_string(i) + " is not finite (NaN or Inf)");
      vec3 w = vec3(transform * glm::vec4(p, 1.0f));
      if (!all_finite(w)) fail(pos_field, "vertex " + std::to_string(i) + " is not finite after its node transform");
      mesh.positions.push_back(w);
    }
    uint32_t material_id = static_cast<uint32_t>(materials.size());
    materials.push_back(material(prim.material));
    for (size_t t = 0; t + 2 < tris.size(); t += 3) {
      mesh.indices.push_back(base + tris[t]);
      mesh.indices.push_back(base + tris[t + (flip ? 2 : 1)]);
      mesh.indices.push_back(base + tris[t + (flip ? 1 : 2)]);
      mesh.material_of_triangle.push_back(material_id);
    }
  }

  glm::mat4 local_transform(const tinygltf::Node& node, const std::string& field) const {
    if (node.matrix.size() == 16) {
      glm::mat4 m;
      for (int i = 0; i < 16; ++i) glm::value_ptr(m)[i] = static_cast<float>(node.matrix[i]);
      return m;
    }
    if (!node.matrix.empty()) fail(field + ".matrix", "must have 16 numbers");
    glm::mat4 m(1.0f);
    if (node.translation.size() == 3)
      m = glm::translate(m, vec3(node.translation[0], node.translation[1], node.translation[2]));
    if (node.rotation.size() == 4)
      m *= glm::mat4_cast(glm::quat(static_cast<float>(node.rotation[3]), static_cast<float>(node.rotation[0]),
                                    static_cast<float>(node.rotation[1]), static_cast<float>(node.rotation[2])));
    if (node.scale.size() == 3) m = glm::scale(m, vec3(node.scale[0], node.scale[1], node.scale[2]));
    return m;
  }

  void node(int index, const glm::mat4& parent, int depth, Mesh& mesh, std::vector<Material>& materials) {
    const std::string field = "nodes[" + std::to_string(index) + "]";
    if (index < 0 || index >= static_cast<int>(model_.nodes.size())) fail(field, "no such node");
    if (depth > 64) fail(field, "node hierarchy deeper than 64 (a cycle?)");
    const tinygltf::Node& n = model_.nodes[index];
    glm::mat4 transform = parent * local_transform(n, field);
    if (n.mesh >= 0) {
      if (n.mesh >= static_cast<int>(model_.meshes.size())) fail(field + ".mesh", "no such mesh");
      const tinygltf::Mesh& m = model_.meshes[n.mesh];
      for (size_t p = 0; p < m.primitives.size(); ++p)
        primitive(m.primitives[p], transform,
                  "meshes[" + std::to_string(n.mesh) + "].primitives[" + std::to_string(p) + "]", mesh, materials);
    }
    for (int child : n.children) node(child, transform, depth + 1, mesh, materials);
  }

  void read(Mesh& mesh, std::vector<Material>& materials) {
    if (model_.scenes.empty()) {
      // No scene: every mesh once, untransformed.
      for (size_t m = 0; m < model_.meshes.size(); ++m)
        for (size_t p = 0; p < model_.meshes[m].primitives.size(); ++p)
          primitive(model_.meshes[m].primitives[p], glm::mat4(1.0f),
                    "meshes[" + std::to_string(m) + "].primitives[" + std::to_string(p) + "]", mesh, materials);
      return;
    }
    int scene = model_.defaultScene >= 0 ? model_.defaultScene : 0;
    if (scene >= static_cast<int>(model_.scenes.size())) fail("scene", "no such scene");
    for (int root : model_.scenes[scene].nodes) node(root, glm::mat4(1.0f), 0, mesh, materials);
  }

 private:
  const tinygltf::Model& model_;
  std::string path_;
};

}  // namespace

Mesh read_gltf(const std::string& path) {
  tinygltf::TinyGLTF loader;
  tinygltf::Model model;
  std::string err, warn;
  bool ok = has_extension(path, ".glb") ? loader.LoadBinaryFromFile(&model, &err, &warn, path)
                                        : loader.LoadASCIIFromFile(&model, &err, &warn, path);
  if (!ok) {
    std::string why = err.empty() ? "not a valid glTF 2.0 file" : err;
    while (!why.empty() && (why.back() == '\n' || why.back() == '\r')) why.pop_back();
    for (char& c : why)
      if (c == '\n') c = ' ';
    throw InputError(path, "", "malformed glTF: " + why);
  }
  Mesh mesh;
  GltfReader(model, path).read(mesh, mesh.materials);
  return mesh;
}

}  // namespace bakefarm
