// exr_io.cpp: OpenImageIO writer for tile results.
#include "bake/exr_io.h"

#include "util/check.h"

#include <OpenImageIO/imageio.h>

#include <cmath>
#include <filesystem>
#include <stdexcept>

namespace bakefarm {

void write_tile_exr(const std::string& path, const Job& job, const TileResult& tile) {
  using OIIO::TypeDesc;
  std::vector<std::string> names;
  std::vector<TypeDesc> formats;
  const TypeDesc value_type = job.product == Product::kHeight ? TypeDesc::FLOAT : TypeDesc::HALF;
  if (tile.channels == 3) names = {"R", "G", "B"};
  else names = {"Y"};
  formats.assign(names.size(), value_type);
  names.push_back("valid");
  formats.push_back(TypeDesc::HALF);
  if (job.product != Product::kHeight) {
    names.push_back("n");
    formats.push_back(TypeDesc::FLOAT);
    for (int c = 0; c < tile.channels; ++c) {
      names.push_back(std::string("var.") + (tile.channels == 3 ? "RGB"[c] : 'Y'));
      formats.push_back(TypeDesc::FLOAT);
    }
    for (int c = 0; c < tile.channels; ++c) {
      names.push_back(std::string("se.") + (tile.channels == 3 ? "RGB"[c] : 'Y'));
      formats.push_back(TypeDesc::FLOAT);
    }
  }
  const int nch = static_cast<int>(names.size());
  OIIO::ImageSpec spec(tile.width, tile.height, nch, TypeDesc::FLOAT);
  spec.channelnames = names;
  spec.channelformats = formats;
  spec.attribute("compression", "zip");
  spec.attribute("DateTime", "");  // no timestamp: a re-bake must give the same bytes (same sha256)
  spec.attribute("bakefarm:job_id", job.job_id);
  spec.attribute("bakefarm:product", product_name(job.product));
  spec.attribute("bakefarm:level", job.level);
  spec.attribute("bakefarm:height", static_cast<float>(job.zone.levels[job.level]));
  // A string: OpenEXR has no attribute type for four plain integers, and OIIO drops int[4].
  spec.attribute("bakefarm:tile", std::to_string(job.tile.x) + "," + std::to_string(job.tile.y) + "," +
                                      std::to_string(job.tile.width) + "," + std::to_string(job.tile.height));
  spec.attribute("bakefarm:samples", job.samples);
  spec.attribute("bakefarm:seed", std::to_string(job.seed));
  spec.attribute("bakefarm:baker_version", BAKEFARM_VERSION);

  const size_t texels = static_cast<size_t>(tile.width) * tile.height;
  std::vector<float> pixels(texels * nch);
  for (size_t t = 0; t < texels; ++t) {
    float* px = &pixels[t * nch];
    int k = 0;
    for (int c = 0; c < tile.channels; ++c) {
      float v = tile.value[t * tile.channels + c];
      // Half has no finite value past 65504: saturate instead of writing Inf.
      px[k++] = value_type == TypeDesc::HALF ? std::fmin(v, 65504.0f) : v;
    }
    px[k++] = tile.valid[t];
    if (job.product != Product::kHeight) {
      px[k++] = tile.count[t];
      for (int c = 0; c < tile.channels; ++c) px[k++] = tile.variance[t * tile.channels + c];
      for (int c = 0; c < tile.channels; ++c) px[k++] = tile.error[t * tile.channels + c];
    }
  }

  const std::string temp = path + ".partial.exr";
  auto out = OIIO::ImageOutput::create(temp);
  if (!out) throw std::runtime_error("cannot create an EXR writer for " + path);
  if (!out->open(temp, spec) || !out->write_image(TypeDesc::FLOAT, pixels.data()) || !out->close())
    throw std::runtime_error("cannot write " + path + ": " + out->geterror());
  std::filesystem::rename(temp, path);
}

}  // namespace bakefarm
