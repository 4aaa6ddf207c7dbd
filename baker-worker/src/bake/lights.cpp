// lights.cpp: sky models, the envmap lookup and local light sampling.
#include "bake/lights.h"

#include "util/check.h"

#include <OpenImageIO/imagebuf.h>
#include <OpenImageIO/imagebufalgo.h>

#include <algorithm>
#include <map>
#include <tuple>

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
      build_distribution();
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
      float u, v;
      lat_long(d, u, v);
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

void Sky::lat_long(const vec3& d, float& u, float& v) const {
  // Azimuth clockwise from north (-z) towards east (+x).
  float phi = std::atan2(d.x, -d.z) - spec_.envmap_rotation;
  u = phi / (2 * kPi);
  u -= std::floor(u);
  v = std::acos(std::clamp(d.y, -1.0f, 1.0f)) * kInvPi;
}

float Sky::mean_luminance() const {
  switch (spec_.type) {
    case SkySpec::Type::kConstant: return luminance(spec_.radiance);
    case SkySpec::Type::kGradient:  // the upper hemisphere's mean is horizon + (zenith - horizon) / 2
      return 0.5f * (luminance(spec_.horizon + (spec_.zenith - spec_.horizon) * 0.5f) + luminance(spec_.ground));
    case SkySpec::Type::kEnvmap: {
      double sum = 0;
      for (int y = 0; y < height_; ++y) {
        double row = 0;
        for (int x = 0; x < width_; ++x) row += luminance(texels_[static_cast<size_t>(y) * width_ + x]);
        sum += row * texel_solid_angle(y);
      }
      return static_cast<float>(sum / (4 * M_PI));
    }
  }
  return 0.0f;
}

float Sky::texel_solid_angle(int row) const {
  // A lat-long texel spans 2 pi / width in azimuth and rows [row, row + 1] / height of pi in polar angle.
  double c0 = std::cos(M_PI * row / height_), c1 = std::cos(M_PI * (row + 1) / height_);
  return static_cast<float>(2 * M_PI / width_ * (c0 - c1));
}

void Sky::build_distribution() {
  if (black_) return;
  const size_t w = static_cast<size_t>(width_), h = static_cast<size_t>(height_);
  std::vector<double> weight(w * h);
  double total = 0;
  for (size_t y = 0; y < h; ++y) {
    const double omega = texel_solid_angle(static_cast<int>(y));
    for (size_t x = 0; x < w; ++x) {
      // The bilinear lookup reaches half a texel into the neighbours: take the brightest of the 3 x 3.
      float brightest = 0;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          size_t yy = static_cast<size_t>(std::clamp(static_cast<int>(y) + dy, 0, height_ - 1));
          size_t xx = (x + w + static_cast<size_t>(dx + 1) - 1) % w;
          brightest = std::fmax(brightest, luminance(texels_[yy * w + xx]));
        }
      weight[y * w + x] = brightest * omega;
      total += weight[y * w + x];
    }
  }
  if (!(total > 0)) return;
  marginal_.assign(h + 1, 0.0);
  conditional_.assign(h * (w + 1), 0.0);
  texel_probability_.assign(w * h, 0.0f);
  for (size_t y = 0; y < h; ++y) {
    double row = 0;
    double* c = &conditional_[y * (w + 1)];
    for (size_t x = 0; x < w; ++x) {
      row += weight[y * w + x];
      c[x + 1] = row;
      texel_probability_[y * w + x] = static_cast<float>(weight[y * w + x] / total);
    }
    for (size_t x = 1; x <= w; ++x) c[x] = row > 0 ? c[x] / row : static_cast<double>(x) / w;
    c[w] = 1.0;
    marginal_[y + 1] = marginal_[y] + row;
  }
  for (double& m : marginal_) m /= total;
  marginal_.back() = 1.0;
}

namespace {
// The bin of a cumulative distribution (n + 1 entries from 0 to 1) that holds u, skipping empty
// bins, and where u lies within it (0..1).
size_t invert_cdf(const double* cdf, size_t n, double u, double& within) {
  size_t i = static_cast<size_t>(std::upper_bound(cdf, cdf + n + 1, u) - cdf);
  i = std::clamp<size_t>(i, 1, n) - 1;
  while (i + 1 < n && !(cdf[i + 1] > cdf[i])) ++i;  // u exactly on the edge of an empty bin
  const double width = cdf[i + 1] - cdf[i];
  within = width > 0 ? std::clamp((u - cdf[i]) / width, 0.0, std::nextafter(1.0, 0.0)) : 0.5;
  return i;
}
}  // namespace

EmitterDirection Sky::sample(Sample2 u) const {
  EmitterDirection out;
  if (!can_sample()) return out;
  double fy, fx;
  const size_t y = invert_cdf(marginal_.data(), static_cast<size_t>(height_), u.u0, fy);
  const size_t x = invert_cdf(&conditional_[y * (width_ + 1)], static_cast<size_t>(width_), u.u1, fx);
  const float p = texel_probability_[y * width_ + x];
  if (!(p > 0)) return out;
  // Uniform in solid angle within the texel: azimuth uniform, cos(polar angle) uniform.
  const double c0 = std::cos(M_PI * y / height_), c1 = std::cos(M_PI * (y + 1) / height_);
  const double cos_t = c0 + fy * (c1 - c0);
  const double sin_t = std::sqrt(std::max(0.0, 1 - cos_t * cos_t));
  const double phi = 2 * M_PI * (x + fx) / width_ + spec_.envmap_rotation;
  out.direction = glm::normalize(vec3(static_cast<float>(sin_t * std::sin(phi)), static_cast<float>(cos_t),
                                      static_cast<float>(-sin_t * std::cos(phi))));
  out.pdf = p / texel_solid_angle(static_cast<int>(y));
  out.radiance = radiance(out.direction);
  return out;
}

float Sky::pdf(const vec3& d) const {
  if (!can_sample()) return 0.0f;
  float u, v;
  lat_long(d, u, v);
  const int x = std::clamp(static_cast<int>(u * width_), 0, width_ - 1);
  const int y = std::clamp(static_cast<int>(v * height_), 0, height_ - 1);
  return texel_probability_[static_cast<size_t>(y) * width_ + x] / texel_solid_angle(y);
}

EmissiveTriangles::EmissiveTriangles(const Scene& scene) : scene_(scene) {
  std::vector<double> power;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
    const vec3 e = scene.material(t).emission;
    if (!(max_component(e) > 0)) continue;
    vec3 a, b, c;
    scene.triangle(t, a, b, c);
    const double area = 0.5 * glm::length(glm::cross(b - a, c - a));
    const double p = area * std::fmax(luminance(e), 1e-12f);
    if (!(p > 0) || !std::isfinite(p)) continue;
    primitives_.push_back(t);
    power.push_back(p);
  }
  cdf_.assign(primitives_.size() + 1, 0.0);
  for (size_t i = 0; i < power.size(); ++i) cdf_[i + 1] = cdf_[i] + power[i];
  const double total = cdf_.back();
  power_ = kPi * total;
  pdf_area_.resize(primitives_.size());
  for (size_t i = 0; i < primitives_.size(); ++i) {
    vec3 a, b, c;
    scene.triangle(primitives_[i], a, b, c);
    const double area = 0.5 * glm::length(glm::cross(b - a, c - a));
    // Probability of the triangle over its area: power / total / area = luminance / total.
    pdf_area_[i] = static_cast<float>(power[i] / total / area);
  }
  for (double& x : cdf_) x /= total > 0 ? total : 1.0;
  if (!cdf_.empty()) cdf_.back() = 1.0;
  build_clusters(power);
}

void EmissiveTriangles::build_clusters(const std::vector<double>& power) {
  // Cells by the centroid, in the order of their first triangle (primitives_ is sorted): the
  // same clusters on every machine.
  std::map<std::tuple<int, int, int>, size_t> cell_cluster;
  cluster_of_.resize(primitives_.size());
  luminance_share_.resize(primitives_.size());
  std::vector<std::pair<vec3, vec3>> box;
  for (size_t i = 0; i < primitives_.size(); ++i) {
    vec3 a, b, c;
    scene_.triangle(primitives_[i], a, b, c);
    const vec3 centroid = (a + b + c) / 3.0f;
    const auto key = std::make_tuple(static_cast<int>(std::floor(centroid.x / kClusterCell)),
                                     static_cast<int>(std::floor(centroid.y / kClusterCell)),
                                     static_cast<int>(std::floor(centroid.z / kClusterCell)));
    auto [it, added] = cell_cluster.emplace(key, clusters_.size());
    if (added) {
      clusters_.emplace_back();
      box.emplace_back(a, a);
    }
    const size_t k = it->second;
    cluster_of_[i] = static_cast<uint32_t>(k);
    clusters_[k].members.push_back(static_cast<uint32_t>(i));
    for (const vec3& v : {a, b, c}) {
      box[k].first = glm::min(box[k].first, v);
      box[k].second = glm::max(box[k].second, v);
    }
  }
  for (size_t k = 0; k < clusters_.size(); ++k) {
    Cluster& cl = clusters_[k];
    const vec3 centre = 0.5f * (box[k].first + box[k].second), half = 0.5f * (box[k].second - box[k].first);
    cl.cdf.assign(cl.members.size() + 1, 0.0);
    for (size_t m = 0; m < cl.members.size(); ++m) cl.cdf[m + 1] = cl.cdf[m] + power[cl.members[m]];
    const double cluster_power = cl.cdf.back();
    for (double& x : cl.cdf) x /= cluster_power;
    cl.cdf.back() = 1.0;
    centre_x_.push_back(centre.x);
    centre_y_.push_back(centre.y);
    centre_z_.push_back(centre.z);
    radius2_.push_back(std::fmax(glm::dot(half, half), 1e-4f));
    cluster_power_.push_back(static_cast<float>(cluster_power));
    for (uint32_t i : cl.members) {
      vec3 a, b, c;
      scene_.triangle(primitives_[i], a, b, c);
      const double area = 0.5 * glm::length(glm::cross(b - a, c - a));
      // Its probability within the cluster over its area: power / cluster power / area.
      luminance_share_[i] = static_cast<float>(power[i] / cluster_power / area);
    }
  }
}

namespace {
// The clusters' weights seen from one receiver: on the stack for up to kOnStack clusters (a zone
// with more pays an allocation).
struct WeightBuffer {
  static constexpr size_t kOnStack = 256;
  explicit WeightBuffer(size_t n) : heap(n > kOnStack ? n : 0) {}
  float* data() { return heap.empty() ? stack : heap.data(); }
  float stack[kOnStack];
  std::vector<float> heap;
};
}  // namespace

float EmissiveTriangles::cluster_weights(const vec3& receiver, float* weights) const {
  const size_t n = clusters_.size();
  for (size_t k = 0; k < n; ++k) {
    const float dx = centre_x_[k] - receiver.x, dy = centre_y_[k] - receiver.y, dz = centre_z_[k] - receiver.z;
    const float d2 = dx * dx + dy * dy + dz * dz;
    weights[k] = cluster_power_[k] / (d2 > radius2_[k] ? d2 : radius2_[k]);  // (a plain max vectorises)
  }
  float total = 0;
  for (size_t k = 0; k < n; ++k) total += weights[k];
  return total;
}

size_t EmissiveTriangles::choose_near(const vec3& receiver, Sample2 pick, float& pdf_area) const {
  pdf_area = 0;
  WeightBuffer buffer(clusters_.size());
  const float* weights = buffer.data();
  const float total = cluster_weights(receiver, buffer.data());
  if (!(total > 0)) return 0;
  const double u = (static_cast<double>(pick.u0) + static_cast<double>(pick.u1) * 0x1p-24) * total;
  size_t chosen = clusters_.size() - 1;
  double run = 0, weight = weights[chosen], before = total - weight;
  for (size_t k = 0; k < clusters_.size(); ++k) {
    if (run + weights[k] > u) {
      chosen = k;
      weight = weights[k];
      before = run;
      break;
    }
    run += weights[k];
  }
  const Cluster& cl = clusters_[chosen];
  // The rest of the number picks the triangle (stratified within the cluster's share).
  const double rest = std::clamp((u - before) / weight, 0.0, std::nextafter(1.0, 0.0));
  double within;
  const size_t m = invert_cdf(cl.cdf.data(), cl.members.size(), rest, within);
  const size_t i = cl.members[m];
  pdf_area = static_cast<float>(weight / total) * luminance_share_[i];
  return i;
}

EmitterDirection EmissiveTriangles::sample_near(const vec3& receiver, Sample2 pick, Sample2 point) const {
  if (empty()) return {};
  float pdf_area = 0;
  const size_t i = choose_near(receiver, pick, pdf_area);
  if (!(pdf_area > 0)) return {};
  return point_on(i, receiver, point, pdf_area);
}

EmissiveTriangles::EmitterPoint EmissiveTriangles::point(const vec3& receiver, Sample2 pick, Sample2 point,
                                                         bool near) const {
  EmitterPoint out;
  if (empty()) return out;
  const size_t i = near ? choose_near(receiver, pick, out.pdf_area) : choose_by_power(pick, out.pdf_area);
  out.primitive = primitives_[i];
  out.position = uniform_point(i, point);
  out.normal = scene_.normal(out.primitive);
  out.radiance = scene_.material(out.primitive).emission;
  return out;
}

size_t EmissiveTriangles::entry(uint32_t primitive) const {
  auto it = std::lower_bound(primitives_.begin(), primitives_.end(), primitive);
  return it != primitives_.end() && *it == primitive ? static_cast<size_t>(it - primitives_.begin()) : size();
}

float EmissiveTriangles::pdf_area_near(uint32_t primitive, const vec3& receiver) const {
  const size_t i = entry(primitive);
  if (i == size()) return 0.0f;
  WeightBuffer buffer(clusters_.size());
  const float total = cluster_weights(receiver, buffer.data());
  return total > 0 ? buffer.data()[cluster_of_[i]] / total * luminance_share_[i] : 0.0f;
}

float EmissiveTriangles::pdf_area(uint32_t primitive) const {
  const size_t i = entry(primitive);
  return i == size() ? 0.0f : pdf_area_[i];
}

size_t EmissiveTriangles::choose_by_power(Sample2 pick, float& pdf_area) const {
  // Both numbers of `pick` make one of 48 bits: a triangle of tiny power can still be chosen.
  double within;
  const double u = static_cast<double>(pick.u0) + static_cast<double>(pick.u1) * 0x1p-24;
  const size_t i = invert_cdf(cdf_.data(), primitives_.size(), u, within);
  pdf_area = pdf_area_[i];
  return i;
}

EmitterDirection EmissiveTriangles::sample(const vec3& receiver, Sample2 pick, Sample2 point) const {
  if (empty()) return {};
  float pdf_area = 0;
  const size_t i = choose_by_power(pick, pdf_area);
  return point_on(i, receiver, point, pdf_area);
}

EmitterDirection EmissiveTriangles::point_on(size_t i, const vec3& receiver, Sample2 point, float pdf_area) const {
  EmitterDirection out;
  const vec3 y = uniform_point(i, point);
  const vec3 to = y - receiver;
  const float d2 = glm::dot(to, to);
  if (!(d2 > 0)) return out;
  out.distance = std::sqrt(d2);
  out.direction = to / out.distance;
  const float cos_e = -glm::dot(out.direction, scene_.normal(primitives_[i]));
  if (!(cos_e > 0)) return out;  // behind the emitting face
  out.pdf = to_solid_angle(pdf_area, out.distance, cos_e);
  out.radiance = scene_.material(primitives_[i]).emission;
  out.primitive = primitives_[i];
  return out;
}

vec3 EmissiveTriangles::uniform_point(size_t i, Sample2 point) const {
  vec3 a, b, c;
  scene_.triangle(primitives_[i], a, b, c);
  // Uniform on the triangle (square-root parameterisation).
  const float s = std::sqrt(point.u0);
  const float b0 = 1 - s, b1 = point.u1 * s;
  return a * b0 + b * b1 + c * (1 - b0 - b1);
}

LocalLights::LocalLights(const LightingSpec& spec) {
  for (const auto& p : spec.point_lights)
    lights_.push_back({p.position, vec3(0, -1, 0), p.intensity, -1.0f, -1.0f, false});
  for (const auto& s : spec.spot_lights)
    lights_.push_back({s.position, s.direction, s.intensity, s.cos_outer, s.cos_inner, true});
  float total = 0;
  for (size_t i = 0; i < lights_.size(); ++i) {
    total += std::fmax(power(i), 1e-12f);
    cdf_.push_back(total);
  }
  for (float& c : cdf_) c /= total;
  if (!cdf_.empty()) cdf_.back() = 1.0f;
}

float LocalLights::power(size_t index) const {
  // Power-proportional choice: intensity times the solid angle it radiates into.
  const Light& l = lights_[index];
  const float solid_angle = l.spot ? 2 * kPi * (1 - l.cos_outer) : 4 * kPi;
  return luminance(l.intensity) * solid_angle;
}

float LocalLights::falloff(const Light& l, float cos_axis) {
  if (!l.spot) return 1;
  if (cos_axis <= l.cos_outer) return 0;
  if (cos_axis >= l.cos_inner) return 1;
  const float t = (cos_axis - l.cos_outer) / (l.cos_inner - l.cos_outer);
  return t * t * (3 - 2 * t);
}

LightSample LocalLights::evaluate(size_t index, const vec3& receiver) const {
  const Light& l = lights_[index];
  LightSample s;
  vec3 to = l.position - receiver;
  float d2 = glm::dot(to, to);
  if (!(d2 > 1e-8f)) return s;
  s.distance = std::sqrt(d2);
  s.direction = to / s.distance;
  const float f = falloff(l, glm::dot(-s.direction, l.direction));
  if (!(f > 0)) return s;
  s.irradiance = l.intensity * (f / d2);
  return s;
}

LocalLights::Emission LocalLights::emit(size_t index, Sample2 u) const {
  const Light& l = lights_[index];
  Emission e;
  if (l.spot) {
    e.direction = uniform_cone(l.direction, l.cos_outer, u.u0, u.u1);
    e.pdf = 1.0f / (2 * kPi * (1 - l.cos_outer));
  } else {
    e.direction = uniform_sphere(u.u0, u.u1);
    e.pdf = 0.25f * kInvPi;
  }
  e.intensity = l.intensity * falloff(l, glm::dot(e.direction, l.direction));
  return e;
}

float LocalLights::emission_pdf(size_t index, const vec3& direction) const {
  const Light& l = lights_[index];
  if (!l.spot) return 0.25f * kInvPi;
  return glm::dot(direction, l.direction) > l.cos_outer ? 1.0f / (2 * kPi * (1 - l.cos_outer)) : 0.0f;
}

float LocalLights::pick_probability(size_t index) const {
  return cdf_[index] - (index ? cdf_[index - 1] : 0.0f);
}

bool LocalLights::sample(const vec3& receiver, float u, LightSample& out, float& pick_weight, size_t* index) const {
  if (lights_.empty()) return false;
  size_t i = std::lower_bound(cdf_.begin(), cdf_.end(), u) - cdf_.begin();
  i = std::min(i, lights_.size() - 1);
  float p = pick_probability(i);
  if (!(p > 0)) return false;
  pick_weight = 1.0f / p;
  if (index) *index = i;
  out = evaluate(i, receiver);
  return max_component(out.irradiance) > 0;
}

}  // namespace bakefarm
