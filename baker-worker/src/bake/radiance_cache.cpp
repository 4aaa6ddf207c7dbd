// radiance_cache.cpp: lazily filled, deterministic surface radiance cache.
#include "bake/radiance_cache.h"

#include "bake/samplers.h"
#include "util/check.h"

#include <algorithm>
#include <cstdio>
#include <mutex>
#include <sstream>

namespace bakefarm {

namespace {
constexpr int kMaxGrid = 4096;  // sub-triangle grid of at most 4096 x 4096 cells per triangle
constexpr int kMaxLod = 15;
constexpr uint64_t kIndexBits = 26, kLodBits = 4;
}  // namespace

int RadianceCache::lod(float t) const {
  // A cell seen from distance t may be up to t * cache_angle wide: far surfaces use coarser
  // cells, so a slice's rays share entries instead of each far hit paying for a new one. The
  // level is a function of the hit distance only.
  double w = t * settings_.cache_angle / cell_;
  if (!(w > 1)) return 0;
  return std::min(kMaxLod, static_cast<int>(std::ceil(std::log2(w))));
}

RadianceCache::RadianceCache(const Scene& scene, const LightingSpec& lighting, const BakeSettings& settings,
                             double cell, uint64_t seed)
    : scene_(scene),
      sky_(lighting.sky),
      settings_(settings),
      integrator_(scene, lighting, sky_, settings_),
      cell_(cell),
      samples_(settings.cache_samples),
      seed_(seed) {
  CHECK(cell_ > 0);
}

int RadianceCache::grid_resolution(uint32_t primitive, int lod) const {
  vec3 a, b, c;
  scene_.triangle(primitive, a, b, c);
  float longest = std::fmax(glm::length(b - a), std::fmax(glm::length(c - a), glm::length(c - b)));
  double k = std::ceil(longest / std::ldexp(cell_, lod));
  return static_cast<int>(std::clamp(k, 1.0, static_cast<double>(kMaxGrid)));
}

uint64_t RadianceCache::cell_key(uint32_t primitive, int lod, int k, float u, float v) {
  // (u, v): Embree's barycentrics, p = (1 - u - v) a + u b + v c. The square (i, j) of the
  // k x k grid in (u, v) holds a lower and an upper sub-triangle.
  float fu = std::clamp(u, 0.0f, 1.0f) * k, fv = std::clamp(v, 0.0f, 1.0f) * k;
  int i = std::min(static_cast<int>(fu), k - 1), j = std::min(static_cast<int>(fv), k - 1);
  bool upper = (fu - i) + (fv - j) > 1.0f && i + j <= k - 2;
  if (i + j > k - 1) {  // rounding past the hypotenuse
    j = std::max(0, k - 1 - i);
    upper = false;
  }
  uint64_t index = (static_cast<uint64_t>(i) * k + j) * 2 + (upper ? 1 : 0);
  return (static_cast<uint64_t>(primitive) << (kIndexBits + kLodBits)) | (static_cast<uint64_t>(lod) << kIndexBits) |
         index;
}

vec3 RadianceCache::compute(const SurfaceHit& hit, uint64_t key, int k, int level) const {
  vec3 a, b, c;
  scene_.triangle(hit.primitive, a, b, c);
  const uint64_t index = key & ((1ull << kIndexBits) - 1);
  const bool upper = index & 1;
  const int i = static_cast<int>((index >> 1) / k), j = static_cast<int>((index >> 1) % k);
  // Corners of the sub-triangle in (u, v).
  float u0, v0, du1, dv1, du2, dv2;
  const float s = 1.0f / k;
  if (!upper) {
    u0 = i * s;
    v0 = j * s;
    du1 = s;
    dv1 = 0;
    du2 = 0;
    dv2 = s;
  } else {
    u0 = (i + 1) * s;
    v0 = (j + 1) * s;
    du1 = -s;
    dv1 = 0;
    du2 = 0;
    dv2 = -s;
  }
  const vec3 n = hit.normal;
  SurfaceHit at;
  at.hit = true;
  at.normal = n;
  at.material = hit.material;
  at.primitive = hit.primitive;
  const uint64_t stream_key = hash_combine(seed_, key);
  const bool random = settings_.sampler == SamplerKind::kRandom;
  dvec3 sum(0);
  int valid = 0;
  // A cell smaller than a full one (a small triangle's only cell) takes fewer samples, in
  // proportion to its area: many tiny triangles (terrain, detail) would otherwise cost a full
  // cell each; their noise is averaged by the many samples that hit neighbouring cells.
  const double full = 0.5 * std::ldexp(cell_, level) * std::ldexp(cell_, level);
  const double area = 0.5 * glm::length(glm::cross(b - a, c - a)) / (static_cast<double>(k) * k);
  const int samples = std::clamp(static_cast<int>(std::ceil(samples_ * area / full)), 1, samples_);
  for (int sample = 0; sample < samples; ++sample) {
    SampleStream stream(stream_key, static_cast<uint32_t>(sample), random);
    Sample2 q = stream.next_2d();
    // Uniform point in the sub-triangle (fold the unit square).
    float x = q.u0, y = q.u1;
    if (x + y > 1) {
      x = 1 - x;
      y = 1 - y;
    }
    float u = u0 + x * du1 + y * du2, v = v0 + x * dv1 + y * dv2;
    at.position = a * (1 - u - v) + b * u + c * v;
    // Inside a solid (the surface runs through it): the ray along the normal meets a back face.
    SurfaceHit up = scene_.intersect(at.position + n * scene_.ray_epsilon(at.position), n);
    if (up.hit && up.back_face) continue;
    vec3 L = integrator_.incoming(at, -n, stream);
    sum += dvec3(L);
    ++valid;
  }
  return valid ? vec3(sum / static_cast<double>(valid)) : vec3(0);
}

vec3 RadianceCache::lookup(const SurfaceHit& hit) const {
  const int level = lod(hit.t);
  const int k = grid_resolution(hit.primitive, level);
  const uint64_t key = cell_key(hit.primitive, level, k, hit.u, hit.v);
  {
    tbb::concurrent_hash_map<uint64_t, vec3>::const_accessor found;
    if (map_.find(found, key)) return found->second;
  }
  vec3 value = compute(hit, key, k, level);
  CHECK(all_finite(value));
  map_.insert({key, value});  // a racing thread computed the very same value
  return value;
}

namespace {

std::string hex(float f) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%a,", static_cast<double>(f));
  return buf;
}
std::string hex(const vec3& v) {
  return hex(v.x) + hex(v.y) + hex(v.z);
}

// Everything the cache's values depend on, besides the scene.
std::string fingerprint(const Scene& scene, const Job& job, double cell) {
  std::ostringstream s;
  const LightingSpec& l = job.lighting;
  s << scene.id() << "|" << job.seed << "|" << cell << "|";
  if (l.sun) s << "sun" << hex(l.sun->direction) << hex(l.sun->irradiance) << hex(l.sun->angular_radius);
  s << "|sky" << static_cast<int>(l.sky.type) << hex(l.sky.radiance) << hex(l.sky.zenith) << hex(l.sky.horizon)
    << hex(l.sky.ground) << l.sky.envmap_path << hex(l.sky.envmap_scale) << hex(l.sky.envmap_rotation);
  for (const auto& p : l.point_lights) s << "|p" << hex(p.position) << hex(p.intensity);
  for (const auto& p : l.spot_lights)
    s << "|s" << hex(p.position) << hex(p.direction) << hex(p.intensity) << hex(p.cos_outer) << hex(p.cos_inner);
  const BakeSettings& b = job.settings;
  s << "|" << b.max_bounces << b.skip_emissive << b.sample_emitters << static_cast<int>(b.sampler) << "|"
    << b.cache_samples << "|" << hex(static_cast<float>(b.cache_angle));
  return s.str();
}

}  // namespace

std::shared_ptr<const RadianceCache> shared_radiance_cache(const Scene& scene, const Job& job) {
  static std::mutex mutex;
  static std::string last_key;
  static std::shared_ptr<const RadianceCache> last;
  double cell =
      job.settings.cache_cell > 0 ? job.settings.cache_cell : (job.zone.x1 - job.zone.x0) / job.zone.resolution;
  std::string key = fingerprint(scene, job, cell);
  std::lock_guard<std::mutex> lock(mutex);
  if (!last || key != last_key) {
    last.reset();  // one cache at a time: a new zone or time of day frees the old one
    last = std::make_shared<RadianceCache>(scene, job.lighting, job.settings, cell,
                                           hash_combine(mix64(job.seed), 0xCAC4E));
    last_key = key;
  }
  return last;
}

}  // namespace bakefarm
