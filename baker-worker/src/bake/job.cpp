// job.cpp: strict reading of the job document; every error names the field.
#include "bake/job.h"

#include "bake/adaptive.h"
#include "bake/estimator_registry.h"
#include "util/check.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

namespace bakefarm {
namespace {

using nlohmann::json;

// A view on one JSON object that remembers its dotted path and refuses unknown keys.
class Fields {
 public:
  Fields(const json& obj, std::string path, const std::string& source)
      : obj_(obj), path_(std::move(path)), source_(source) {
    if (!obj_.is_object()) fail("", "must be an object");
  }
  ~Fields() noexcept(false) {
    if (std::uncaught_exceptions()) return;
    for (auto it = obj_.begin(); it != obj_.end(); ++it)
      if (!seen_.count(it.key())) fail(it.key(), "unknown field");
  }

  [[noreturn]] void fail(const std::string& key, const std::string& why) const {
    throw InputError(source_, name(key), why);
  }
  std::string name(const std::string& key) const {
    if (path_.empty()) return key;
    return key.empty() ? path_ : path_ + "." + key;
  }
  bool has(const std::string& key) {
    seen_.insert(key);
    return obj_.contains(key);
  }
  const json& get(const std::string& key) {
    if (!has(key)) fail(key, "missing");
    return obj_.at(key);
  }
  Fields object(const std::string& key) { return Fields(get(key), name(key), source_); }

  double number(const std::string& key) {
    const json& v = get(key);
    if (!v.is_number()) fail(key, "must be a number");
    double d = v.get<double>();
    if (!std::isfinite(d)) fail(key, "must be finite");
    return d;
  }
  double number_or(const std::string& key, double fallback) { return has(key) ? number(key) : fallback; }
  long long integer(const std::string& key) {
    const json& v = get(key);
    if (!v.is_number_integer()) fail(key, "must be an integer");
    return v.get<long long>();
  }
  std::string string(const std::string& key) {
    const json& v = get(key);
    if (!v.is_string()) fail(key, "must be a string");
    return v.get<std::string>();
  }
  bool boolean_or(const std::string& key, bool fallback) {
    if (!has(key)) return fallback;
    const json& v = obj_.at(key);
    if (!v.is_boolean()) fail(key, "must be true or false");
    return v.get<bool>();
  }
  vec3 vector3(const std::string& key) {
    const json& v = get(key);
    if (!v.is_array() || v.size() != 3) fail(key, "must be an array of 3 numbers");
    vec3 out;
    for (int i = 0; i < 3; ++i) {
      if (!v[i].is_number() || !std::isfinite(v[i].get<double>())) fail(key, "must be an array of 3 finite numbers");
      out[i] = v[i].get<float>();
    }
    return out;
  }
  vec3 colour(const std::string& key) {
    vec3 c = vector3(key);
    if (c.x < 0 || c.y < 0 || c.z < 0) fail(key, "must not be negative");
    return c;
  }
  const std::string& source() const { return source_; }

 private:
  const json& obj_;
  std::string path_;
  const std::string& source_;
  std::set<std::string> seen_;
};

std::string resolve(const std::string& path, const std::string& base_dir) {
  std::filesystem::path p(path);
  if (p.is_relative() && !base_dir.empty()) p = std::filesystem::path(base_dir) / p;
  return p.lexically_normal().string();
}

bool is_power_of_two(long long v) {
  return v > 0 && (v & (v - 1)) == 0;
}

ZoneSpec parse_zone(Fields f, const std::string& base_dir) {
  ZoneSpec z;
  z.name = f.string("name");
  {
    Fields b = f.object("bounds");
    z.x0 = b.number("x0");
    z.z0 = b.number("z0");
    z.x1 = b.number("x1");
    z.z1 = b.number("z1");
    if (!(z.x1 > z.x0)) b.fail("x1", "must be greater than x0");
    if (!(z.z1 > z.z0)) b.fail("z1", "must be greater than z0");
    if (z.x1 - z.x0 > 1e5 || z.z1 - z.z0 > 1e5) b.fail("", "a zone is at most 100 km a side");
  }
  long long res = f.integer("resolution");
  if (!is_power_of_two(res) || res > 16384)
    f.fail("resolution", "must be a power of two no larger than 16384, got " + std::to_string(res));
  z.resolution = static_cast<int>(res);
  const json& levels = f.get("levels");
  if (!levels.is_array() || levels.empty()) f.fail("levels", "must be a non-empty array of heights");
  int max_levels = 1;
  while ((z.resolution >> max_levels) >= 1) ++max_levels;
  if (static_cast<int>(levels.size()) > max_levels)
    f.fail("levels", std::to_string(levels.size()) + " levels but a " + std::to_string(res) +
                         " texture's mip chain holds " + std::to_string(max_levels));
  for (size_t i = 0; i < levels.size(); ++i) {
    if (!levels[i].is_number() || !std::isfinite(levels[i].get<double>()))
      f.fail("levels", "entry " + std::to_string(i) + " is not a finite number");
    double h = levels[i].get<double>();
    if (i > 0 && !(h > z.levels.back())) f.fail("levels", "heights must strictly increase");
    z.levels.push_back(h);
  }
  const json& geometry = f.get("geometry");
  if (!geometry.is_array()) f.fail("geometry", "must be an array");
  for (size_t i = 0; i < geometry.size(); ++i) {
    Fields g(geometry[i], f.name("geometry[" + std::to_string(i) + "]"), f.source());
    GeometryFile file;
    file.path = resolve(g.string("path"), base_dir);
    if (g.has("sha256")) file.sha256 = g.string("sha256");
    z.geometry.push_back(file);
  }
  return z;
}

LightingSpec parse_lighting(Fields f, const std::string& base_dir) {
  LightingSpec l;
  if (f.has("sun") && !f.get("sun").is_null()) {
    Fields s = f.object("sun");
    Sun sun;
    vec3 d = s.vector3("direction");
    if (glm::length(d) < 1e-6f) s.fail("direction", "must not be zero");
    sun.direction = glm::normalize(d);
    sun.irradiance = s.colour("irradiance");
    sun.angular_radius = static_cast<float>(s.number_or("angular_radius", 0.0));
    if (sun.angular_radius < 0 || sun.angular_radius > 0.5) s.fail("angular_radius", "must be within 0..0.5 radians");
    l.sun = sun;
  }
  Fields sky = f.object("sky");
  std::string type = sky.string("type");
  if (type == "constant") {
    l.sky.type = SkySpec::Type::kConstant;
    l.sky.radiance = sky.colour("radiance");
  } else if (type == "gradient") {
    l.sky.type = SkySpec::Type::kGradient;
    l.sky.zenith = sky.colour("zenith");
    l.sky.horizon = sky.colour("horizon");
    l.sky.ground = sky.colour("ground");
  } else if (type == "envmap") {
    l.sky.type = SkySpec::Type::kEnvmap;
    l.sky.envmap_path = resolve(sky.string("path"), base_dir);
    l.sky.envmap_scale = static_cast<float>(sky.number_or("scale", 1.0));
    l.sky.envmap_rotation = static_cast<float>(sky.number_or("rotation", 0.0));
    if (l.sky.envmap_scale < 0) sky.fail("scale", "must not be negative");
  } else {
    sky.fail("type", "must be constant, gradient or envmap, got '" + type + "'");
  }
  if (f.has("point_lights")) {
    const json& arr = f.get("point_lights");
    if (!arr.is_array()) f.fail("point_lights", "must be an array");
    for (size_t i = 0; i < arr.size(); ++i) {
      Fields p(arr[i], f.name("point_lights[" + std::to_string(i) + "]"), f.source());
      l.point_lights.push_back({p.vector3("position"), p.colour("intensity")});
    }
  }
  if (f.has("spot_lights")) {
    const json& arr = f.get("spot_lights");
    if (!arr.is_array()) f.fail("spot_lights", "must be an array");
    for (size_t i = 0; i < arr.size(); ++i) {
      Fields p(arr[i], f.name("spot_lights[" + std::to_string(i) + "]"), f.source());
      SpotLight s;
      s.position = p.vector3("position");
      vec3 d = p.vector3("direction");
      if (glm::length(d) < 1e-6f) p.fail("direction", "must not be zero");
      s.direction = glm::normalize(d);
      s.intensity = p.colour("intensity");
      s.cos_outer = static_cast<float>(p.number("cos_outer"));
      s.cos_inner = static_cast<float>(p.number("cos_inner"));
      if (s.cos_outer < -1 || s.cos_outer > 1) p.fail("cos_outer", "must be within -1..1");
      if (s.cos_inner < s.cos_outer || s.cos_inner > 1) p.fail("cos_inner", "must be within cos_outer..1");
      l.spot_lights.push_back(s);
    }
  }
  return l;
}

// "a, b or c".
std::string one_of(const std::vector<std::string>& names) {
  std::string out;
  for (size_t i = 0; i < names.size(); ++i) out += (i == 0 ? "" : i + 1 == names.size() ? " or " : ", ") + names[i];
  return out;
}

// The optional estimator settings (docs/job-format.md, "Estimators").
void parse_estimator_settings(Fields& s, BakeSettings& out) {
  if (s.has("estimator")) {
    std::string e = s.string("estimator");
    const std::vector<std::string>& names = estimator_names();
    if (std::find(names.begin(), names.end(), e) == names.end())
      s.fail("estimator", "must be " + one_of(names) + ", got '" + e + "'");
    out.estimator = e;
  }
  out.target_rel_error = s.number_or("target_rel_error", 0.0);
  if (out.target_rel_error < 0 || out.target_rel_error > 1)
    s.fail("target_rel_error", "must be within 0..1 (0: no adaptive sampling)");
  if (s.has("min_samples")) {
    long long m = s.integer("min_samples");
    if (m < 1 || m > (1 << 20)) s.fail("min_samples", "must be within 1..1048576");
    out.min_samples = static_cast<int>(m);
  }
  if (s.has("check_steps")) {
    long long c = s.integer("check_steps");
    if (c < 1 || c > kMaxCheckSteps) s.fail("check_steps", "must be within 1.." + std::to_string(kMaxCheckSteps));
    out.check_steps = static_cast<int>(c);
  }
  if (s.has("error_batches")) {
    long long k = s.integer("error_batches");
    if (k < 1 || k > kMaxErrorBatches) s.fail("error_batches", "must be within 1.." + std::to_string(kMaxErrorBatches));
    out.error_batches = static_cast<int>(k);
  }
  if (s.has("validity")) {
    std::string v = s.string("validity");
    if (v == "paired") out.validity = ValidityRule::kPaired;
    else if (v == "two_sided") out.validity = ValidityRule::kTwoSided;
    else if (v == "w_only") out.validity = ValidityRule::kWOnly;
    else s.fail("validity", "must be paired, two_sided or w_only, got '" + v + "'");
  }
  out.max_backface_fraction = s.number_or("max_backface_fraction", out.max_backface_fraction);
  if (out.max_backface_fraction < 0 || out.max_backface_fraction > 1)
    s.fail("max_backface_fraction", "must be within 0..1 (1: no texel rule)");
  out.min_valid_fraction = s.number_or("min_valid_fraction", out.min_valid_fraction);
  if (out.min_valid_fraction < 0 || out.min_valid_fraction > 1) s.fail("min_valid_fraction", "must be within 0..1");
  out.area_average = s.boolean_or("area_average", true);
  out.skip_emissive = s.boolean_or("skip_emissive", false);
  out.sample_emitters = s.boolean_or("sample_emitters", true);
  out.lights_by_contribution = s.boolean_or("lights_by_contribution", false);
  out.light_connections = s.boolean_or("light_connections", false);
  out.emitters_by_contribution = s.boolean_or("emitters_by_contribution", false);
  if (s.has("connected_vertices")) {
    long long v = s.integer("connected_vertices");
    if (v < 0 || v > kMaxConnectedVertices)
      s.fail("connected_vertices", "must be within 0.." + std::to_string(kMaxConnectedVertices));
    out.connected_vertices = static_cast<int>(v);
  }
  if (s.has("sampler")) {
    std::string k = s.string("sampler");
    if (k == "sobol") out.sampler = SamplerKind::kSobol;
    else if (k == "random") out.sampler = SamplerKind::kRandom;
    else s.fail("sampler", "must be sobol or random, got '" + k + "'");
  }
  out.cache_cell = s.number_or("cache_cell", 0.0);
  if (out.cache_cell < 0) s.fail("cache_cell", "must not be negative");
  out.cache_angle = s.number_or("cache_angle", out.cache_angle);
  if (out.cache_angle < 0 || out.cache_angle > 1) s.fail("cache_angle", "must be within 0..1 radians");
  if (s.has("cache_samples")) {
    long long m = s.integer("cache_samples");
    if (m < 1 || m > (1 << 16)) s.fail("cache_samples", "must be within 1..65536");
    out.cache_samples = static_cast<int>(m);
  }
}

}  // namespace

const char* product_name(Product p) {
  switch (p) {
    case Product::kIrradiance: return "irradiance";
    case Product::kAo: return "ao";
    case Product::kHeight: return "height";
  }
  return "?";
}

Job parse_job(const json& doc, const std::string& source, const std::string& base_dir) {
  Fields f(doc, "", source);
  Job job;
  std::string schema = f.string("schema");
  if (schema != "bakefarm.job/1") f.fail("schema", "unsupported schema '" + schema + "'");
  job.job_id = f.string("job_id");
  job.zone = parse_zone(f.object("zone"), base_dir);
  std::string product = f.string("product");
  if (product == "irradiance") job.product = Product::kIrradiance;
  else if (product == "ao") job.product = Product::kAo;
  else if (product == "height") job.product = Product::kHeight;
  else f.fail("product", "must be irradiance, ao or height, got '" + product + "'");
  const bool has_lighting = f.has("lighting") && !f.get("lighting").is_null();
  if (f.has("times")) {
    if (has_lighting) f.fail("times", "give lighting or times, not both");
    if (job.product != Product::kIrradiance) f.fail("times", "only irradiance jobs have times of day");
    const json& arr = f.get("times");
    if (!arr.is_array() || arr.empty() || arr.size() > kMaxTimesOfDay)
      f.fail("times", "must be an array of 1.." + std::to_string(kMaxTimesOfDay) + " times of day");
    std::set<std::string> ids;
    for (size_t i = 0; i < arr.size(); ++i) {
      Fields t(arr[i], f.name("times[" + std::to_string(i) + "]"), f.source());
      TimeOfDay tod;
      tod.job_id = t.string("job_id");
      if (!ids.insert(tod.job_id).second) t.fail("job_id", "appears twice in times");
      tod.lighting = parse_lighting(t.object("lighting"), base_dir);
      job.times.push_back(std::move(tod));
    }
    job.lighting = job.times[0].lighting;
  } else if (has_lighting) {
    job.lighting = parse_lighting(f.object("lighting"), base_dir);
  } else if (job.product == Product::kIrradiance) {
    f.fail("lighting", "an irradiance job needs lighting");
  }

  long long level = f.integer("level");
  if (level < 0 || level >= static_cast<long long>(job.zone.levels.size()))
    f.fail("level", "must be within 0.." + std::to_string(job.zone.levels.size() - 1));
  if (job.product == Product::kHeight && level != 0) f.fail("level", "height jobs are level 0");
  job.level = static_cast<int>(level);
  {
    Fields t = f.object("tile");
    int size = job.zone.level_size(job.level);
    long long x = t.integer("x"), y = t.integer("y"), w = t.integer("width"), h = t.integer("height");
    if (x < 0 || x >= size) t.fail("x", "outside the level (" + std::to_string(size) + " texels)");
    if (y < 0 || y >= size) t.fail("y", "outside the level (" + std::to_string(size) + " texels)");
    if (w < 1 || x + w > size) t.fail("width", "tile leaves the level");
    if (h < 1 || y + h > size) t.fail("height", "tile leaves the level");
    job.tile = {static_cast<int>(x), static_cast<int>(y), static_cast<int>(w), static_cast<int>(h)};
  }
  long long samples = f.integer("samples");
  if (samples < 1 || samples > (1 << 20)) f.fail("samples", "must be within 1..1048576");
  job.samples = static_cast<int>(samples);
  long long seed = f.integer("seed");
  if (seed < 0) f.fail("seed", "must not be negative");
  job.seed = static_cast<uint64_t>(seed);
  if (f.has("settings")) {
    Fields s = f.object("settings");
    if (s.has("max_bounces")) {
      long long b = s.integer("max_bounces");
      if (b < 1 || b > 1024) s.fail("max_bounces", "must be within 1..1024");
      job.settings.max_bounces = static_cast<int>(b);
    }
    job.settings.include_direct = s.boolean_or("include_direct", false);
    job.settings.ao_radius = s.number_or("ao_radius", job.settings.ao_radius);
    if (!(job.settings.ao_radius > 0)) s.fail("ao_radius", "must be positive");
    parse_estimator_settings(s, job.settings);
  }
  return job;
}

std::vector<const LightingSpec*> job_lightings(const Job& job) {
  if (job.times.empty()) return {&job.lighting};
  std::vector<const LightingSpec*> out;
  for (const TimeOfDay& t : job.times) out.push_back(&t.lighting);
  return out;
}

Job time_job(const Job& job, size_t t) {
  if (job.times.empty()) {
    CHECK(t == 0);
    return job;
  }
  CHECK(t < job.times.size());
  Job one = job;
  one.times.clear();
  one.job_id = job.times[t].job_id;
  one.lighting = job.times[t].lighting;
  return one;
}

Job load_job_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, "", "cannot open the job file");
  json doc;
  try {
    doc = json::parse(in);
  } catch (const json::parse_error& e) {
    throw InputError(path, "", std::string("not valid JSON: ") + e.what());
  }
  std::string base = std::filesystem::path(path).parent_path().string();
  return parse_job(doc, path, base);
}

}  // namespace bakefarm
