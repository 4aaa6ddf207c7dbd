// job.h: one bake job, as the scheduler writes it (docs/job-format.md).
#pragma once

#include "bake/samplers.h"
#include "bake/validity.h"
#include "util/math.h"

#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <vector>

namespace bakefarm {

struct GeometryFile {
  std::string path;    // absolute, or resolved against the job file's folder
  std::string sha256;  // may be empty for local bakes
};

struct ZoneSpec {
  std::string name;
  double x0 = 0, z0 = 0, x1 = 0, z1 = 0;  // footprint, metres
  int resolution = 0;                     // level-0 texels a side, power of two
  std::vector<double> levels;             // slice heights h_k, metres, increasing
  std::vector<GeometryFile> geometry;
  int level_size(int level) const { return resolution >> level; }
};

struct Sun {
  vec3 direction{0, 1, 0};   // unit vector towards the sun
  vec3 irradiance{0};        // RGB W/m^2 on a surface facing the sun
  float angular_radius = 0;  // radians
};

struct SkySpec {
  enum class Type { kConstant, kGradient, kEnvmap } type = Type::kConstant;
  vec3 radiance{0};                             // constant
  vec3 zenith{0}, horizon{0}, ground{0};        // gradient
  std::string envmap_path;                      // envmap
  float envmap_scale = 1, envmap_rotation = 0;  // rotation in radians about +y
};

struct PointLight {
  vec3 position{0};
  vec3 intensity{0};  // RGB W/sr
};

struct SpotLight {
  vec3 position{0}, direction{0, -1, 0};
  vec3 intensity{0};  // RGB W/sr on the axis
  float cos_outer = 0, cos_inner = 1;
};

struct LightingSpec {
  std::optional<Sun> sun;
  SkySpec sky;
  std::vector<PointLight> point_lights;
  std::vector<SpotLight> spot_lights;
};

// A job may carry several times of day of the same tile, baked in one pass (docs/job-format.md,
// "Times of day in one pass"): each has the job id (and so the output file) its own job would
// have, and its lighting.
constexpr size_t kMaxTimesOfDay = 32;
struct TimeOfDay {
  std::string job_id;
  LightingSpec lighting;
};

struct Tile {
  int x = 0, y = 0, width = 0, height = 0;
};

// Which estimator fills a texel (docs/job-format.md, "Estimators"); every field is optional in
// the job and its default is the plain path tracer, so older job documents bake as before.
enum class SamplerKind { kSobol, kRandom };
constexpr int kMaxConnectedVertices = 4;

struct BakeSettings {
  int max_bounces = 64;
  bool include_direct = false;
  double ao_radius = 10.0;
  std::string estimator = "path";  // a name of estimator_registry.h: "path" (reference), "cache" (two-pass)
  double target_rel_error = 0;     // > 0: adaptive: a texel stops at this relative standard error
  int min_samples = 0;             // adaptive: samples before the first check (0: samples / 16, >= 16)
  int check_steps = 1;             // adaptive: convergence checks per doubling of the samples (adaptive.h)
  // The standard error of a texel comes from the spread of the means of this many independently
  // scrambled batches of its samples (1: sqrt(var / n), which ignores the stratification).
  int error_batches = 8;
  ValidityRule validity = ValidityRule::kPaired;  // the sample rule (validity.h)
  double max_backface_fraction = 1;               // the texel rule: inside above this share (1: off)
  double min_valid_fraction = 0.05;               // adaptive: a texel confidently below this is declared invalid early
  bool area_average = true;                       // false: every sample at the texel centre
  bool skip_emissive = false;                     // emissive surfaces contribute nothing (a simplification)
  bool sample_emitters = true;                    // next-event estimation of emissive triangles and envmap skies
  bool lights_by_contribution = false;            // a vertex picks its local light by contribution there (light_pick.h)
  bool light_connections = false;                 // light leaving local lights connected to p (integrators.h)
  bool emitters_by_contribution = false;          // an emitter picked by its cluster's power / d^2 (lights.h)
  int connected_vertices = 0;                     // light connections also to the path's first N hits (integrators.h)
  SamplerKind sampler = SamplerKind::kSobol;
  double cache_cell = 0;     // cache: surface cell size, metres (0: the level-0 texel size)
  int cache_samples = 16;    // cache: path samples per surface cell
  double cache_angle = 0.1;  // cache: a cell at distance t may be t * cache_angle wide
};

struct Job {
  std::string job_id;
  ZoneSpec zone;
  LightingSpec lighting;         // a job with `times`: the first time's
  std::vector<TimeOfDay> times;  // empty: one time of day, `lighting`
  Product product = Product::kIrradiance;
  int level = 0;
  Tile tile;
  int samples = 16;
  uint64_t seed = 1;
  BakeSettings settings;
};

// Parse and validate; `source` names the document in errors (a file path, or "job").
// Relative geometry and envmap paths are resolved against `base_dir`.
Job parse_job(const nlohmann::json& doc, const std::string& source, const std::string& base_dir);
Job load_job_file(const std::string& path);

const char* product_name(Product p);

// The lightings a job bakes: `lighting`, or each of `times` in order.
std::vector<const LightingSpec*> job_lightings(const Job& job);
// The job of time t of a job with times (t = 0 of a job without: the job itself): the job its
// time of day would be alone, with that time's job id and lighting.
Job time_job(const Job& job, size_t t);

}  // namespace bakefarm
