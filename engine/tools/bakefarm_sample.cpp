// bakefarm-sample: look up a bakefarm zone texture with engine/bakefarm_sampler.h.
//
//   bakefarm-sample TEXTURE.exr POINTS.txt     one "x y z" a line -> one "c0 c1 c2 c3 lod" a line
//
// The C++ twin of `bakefarm sample --points`; tests/test_sampler_cpp.py checks the two agree.
// Reads the mip levels with OpenImageIO and the mapping (bounds, level heights) from the
// texture's bakefarm:description metadata; a texture without it is refused (exit code 2).
#include "bakefarm_sampler.h"

#include <OpenImageIO/imageio.h>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: bakefarm-sample TEXTURE POINTS\n");
    return 2;
  }
  const std::string path = argv[1];
  auto in = OIIO::ImageInput::open(path);
  if (!in) {
    std::fprintf(stderr, "%s: cannot open: %s\n", path.c_str(), OIIO::geterror().c_str());
    return 2;
  }
  const std::string raw = in->spec().get_string_attribute("bakefarm:description");
  if (raw.empty()) {
    std::fprintf(stderr, "%s: not a bakefarm texture: no bakefarm:description metadata\n", path.c_str());
    return 2;
  }
  nlohmann::json d;
  try {
    d = nlohmann::json::parse(raw);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: bakefarm:description is not JSON: %s\n", path.c_str(), e.what());
    return 2;
  }
  bakefarm::ZoneMapping m;
  m.x0 = d["bounds"]["x0"].get<float>();
  m.z0 = d["bounds"]["z0"].get<float>();
  m.x1 = d["bounds"]["x1"].get<float>();
  m.z1 = d["bounds"]["z1"].get<float>();
  m.num_levels = d["num_levels"].get<int>();
  if (m.num_levels < 1 || m.num_levels > bakefarm::kMaxLevels) {
    std::fprintf(stderr, "%s: %d levels (1..%d supported)\n", path.c_str(), m.num_levels, bakefarm::kMaxLevels);
    return 2;
  }
  const auto& hs = d["levels"];
  for (int k = 0; k < m.num_levels; ++k) m.heights[k] = hs.empty() ? 0.f : hs.at(k).get<float>();

  std::vector<std::vector<float>> data(m.num_levels);
  std::vector<bakefarm::LevelView> views(m.num_levels);
  for (int k = 0; k < m.num_levels; ++k) {
    if (!in->seek_subimage(0, k)) {
      std::fprintf(stderr, "%s: mip level %d missing\n", path.c_str(), k);
      return 2;
    }
    const OIIO::ImageSpec& s = in->spec();
    data[k].resize(std::size_t(s.width) * s.height * s.nchannels);
    if (!in->read_image(0, k, 0, s.nchannels, OIIO::TypeDesc::FLOAT, data[k].data())) {
      std::fprintf(stderr, "%s: cannot read level %d: %s\n", path.c_str(), k, in->geterror().c_str());
      return 1;
    }
    views[k] = {data[k].data(), s.width, s.nchannels};
  }
  in->close();

  std::ifstream pts(argv[2]);
  if (!pts) {
    std::fprintf(stderr, "%s: cannot open\n", argv[2]);
    return 2;
  }
  std::string line;
  char buf[256];
  std::string out;
  while (std::getline(pts, line)) {
    const auto hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    for (char& c : line)
      if (c == ',') c = ' ';
    std::istringstream ss(line);
    float x, y, z;
    if (!(ss >> x >> y >> z)) continue;
    float lod = 0.f;
    const glm::vec4 v = bakefarm::sample(m, views.data(), glm::vec3(x, y, z), &lod);
    std::snprintf(buf, sizeof buf, "%.9g %.9g %.9g %.9g %.9g\n", v.x, v.y, v.z, v.w, lod);
    out += buf;
  }
  std::fwrite(out.data(), 1, out.size(), stdout);
  return 0;
}
