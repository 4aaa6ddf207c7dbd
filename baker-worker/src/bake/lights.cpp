// lights.cpp: sky models, the envmap lookup and local light sampling.
#include "bake/lights.h"

#include "util/check.h"

#include <OpenImageIO/imagebuf.h>
#include <OpenImageIO/imagebufalgo.h>

#include <algorithm>

namespace bakefarm {

Sky::Sky(const SkySpec& spec) : spec_(spec) {
  switch (spec.type) {
    case SkySpec::Type::kConstant: black_ = max_component(spec.radiance) <= 0; break;
    case SkySpec::Type::kGradient:
      black_ = max_component(spec.zenith) <= 0 && max_component(spec.horizon) <= 0 && max_component(spec.ground) <= 0;
      break;
    case SkySpec::Type::kEnvmap: {
      OIIO::ImageBuf image(spec.envmap_path);
      if (!image.read(0, 0, true, OIIO::TypeDesc::FLOAT))
        throw InputError(spec.envmap_path, "sky.path", "cannot read the sky map: " + image.geterror());
      const OIIO::ImageSpec& s = image.spec();
      if (s.nchannels < 3 || s.width < 2 || s.height < 1)
        throw InputError(spec.envmap_path, "sky.path", "the sky map must be an RGB lat-long image");
      width_ = s.width;
      height_ = s.height;
      std::vector<float> pixels(static_cast<size_t>(width_) * height_ * s.nchannels);
      image.get_pixels(OIIO::ROI::All(), OIIO::TypeDesc::FLOAT, pixels.data());
      texels_.resize(static_cast<size_t>(width_) * height_);
      for (size_t i = 0; i < texels_.size(); ++i) {
        vec3 c(pixels[i * s.nchannels], pixels[i * s.nchannels + 1], pixels[i * s.nchannels + 2]);
        if (!all_finite(c) || c.x < 0 || c.y < 0 || c.z < 0)
          throw InputError(spec.envmap_path, "sky.path", "texel " + std::to_string(i) + " is negative or not finite");
        texels_[i] = c * spec.envmap_scale;
      }
      black_ = spec.envmap_scale <= 0;
      break;
    }
  }
}

vec3 Sky::radiance(const vec3& d) const {
  switch (spec_.type) {
    case SkySpec::Type::kConstant: return spec_.radiance;
    case SkySpec::Type::kGradient:
      if (d.y < 0) return spec_.ground;
      return spec_.horizon + (spec_.zenith - spec_.horizon) * d.y;
    case SkySpec::Type::kEnvmap: {
      // Azimuth clockwise from north (-z) towards east (+x).
      float phi = std::atan2(d.x, -d.z) - spec_.envmap_rotation;
      float u = phi / (2 * kPi);
      u -= std::floor(u);
      float v = std::acos(std::clamp(d.y, -1.0f, 1.0f)) * kInvPi;
      float fx = u * width_ - 0.5f, fy = v * height_ - 0.5f;
      int x0 = static_cast<int>(std::floor(fx)), y0 = static_cast<int>(std::floor(fy));
      float tx = fx - x0, ty = fy - y0;
      auto at = [&](int x, int y) {
        x = ((x % width_) + width_) % width_;
        y = std::clamp(y, 0, height_ - 1);
        return texels_[static_cast<size_t>(y) * width_ + x];
      };
      return (at(x0, y0) * (1 - tx) + at(x0 + 1, y0) * tx) * (1 - ty) +
             (at(x0, y0 + 1) * (1 - tx) + at(x0 + 1, y0 + 1) * tx) * ty;
    }
  }
  return vec3(0);
}

LocalLights::LocalLights(const LightingSpec& spec) {
  for (const auto& p : spec.point_lights)
    lights_.push_back({p.position, vec3(0, -1, 0), p.intensity, -1.0f, -1.0f, false});
  for (const auto& s : spec.spot_lights)
    lights_.push_back({s.position, s.direction, s.intensity, s.cos_outer, s.cos_inner, true});
  float total = 0;
  for (const auto& l : lights_) {
    // Power-proportional choice: intensity times the solid angle it radiates into.
    float solid_angle = l.spot ? 2 * kPi * (1 - l.cos_outer) : 4 * kPi;
    total += std::fmax(luminance(l.intensity) * solid_angle, 1e-12f);
    cdf_.push_back(total);
  }
  for (float& c : cdf_) c /= total;
  if (!cdf_.empty()) cdf_.back() = 1.0f;
}

LightSample LocalLights::evaluate(size_t index, const vec3& receiver) const {
  const Light& l = lights_[index];
  LightSample s;
  vec3 to = l.position - receiver;
  float d2 = glm::dot(to, to);
  if (!(d2 > 1e-8f)) return s;
  s.distance = std::sqrt(d2);
  s.direction = to / s.distance;
  float falloff = 1;
  if (l.spot) {
    float c = glm::dot(-s.direction, l.direction);
    if (c <= l.cos_outer) return s;
    if (c < l.cos_inner) {
      float t = (c - l.cos_outer) / (l.cos_inner - l.cos_outer);
      falloff = t * t * (3 - 2 * t);
    }
  }
  s.irradiance = l.intensity * (falloff / d2);
  return s;
}

bool LocalLights::sample(const vec3& receiver, float u, LightSample& out, float& pick_weight) const {
  if (lights_.empty()) return false;
  size_t i = std::lower_bound(cdf_.begin(), cdf_.end(), u) - cdf_.begin();
  i = std::min(i, lights_.size() - 1);
  float p = cdf_[i] - (i ? cdf_[i - 1] : 0.0f);
  if (!(p > 0)) return false;
  pick_weight = 1.0f / p;
  out = evaluate(i, receiver);
  return max_component(out.irradiance) > 0;
}

}  // namespace bakefarm
