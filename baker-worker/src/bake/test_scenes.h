// test_scenes.h: small closed-form scenes shared by the tests.
#pragma once

#include "bake/bake.h"
#include "bake/estimators.h"
#include "bake/job.h"
#include "bake/scene.h"
#include "util/scratch_dir.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

namespace bakefarm::testing {

// An axis-aligned box; outward faces counter-clockwise seen from outside, or inward (a room).
inline void add_box(Scene& scene, const vec3& lo, const vec3& hi, const Material& m, bool inward = false) {
  std::vector<vec3> p = {{lo.x, lo.y, lo.z}, {hi.x, lo.y, lo.z}, {hi.x, hi.y, lo.z}, {lo.x, hi.y, lo.z},
                         {lo.x, lo.y, hi.z}, {hi.x, lo.y, hi.z}, {hi.x, hi.y, hi.z}, {lo.x, hi.y, hi.z}};
  std::vector<uint32_t> idx = {0, 3, 2, 0, 2, 1,   // -z
                               4, 5, 6, 4, 6, 7,   // +z
                               0, 4, 7, 0, 7, 3,   // -x
                               1, 2, 6, 1, 6, 5,   // +x
                               0, 1, 5, 0, 5, 4,   // -y
                               3, 7, 6, 3, 6, 2};  // +y
  if (inward)
    for (size_t t = 0; t < idx.size(); t += 3) std::swap(idx[t + 1], idx[t + 2]);
  scene.add_mesh(p, idx, m, "box");
}

// A quad a, b, c, d (counter-clockwise seen from its front).
inline void add_quad(Scene& scene, const vec3& a, const vec3& b, const vec3& c, const vec3& d, const Material& m) {
  scene.add_mesh({a, b, c, d}, {0, 1, 2, 0, 2, 3}, m, "quad");
}

// A horizontal quad [x0,x1] x [z0,z1] at height y, facing up or down.
inline void add_horizontal(Scene& scene, float x0, float x1, float z0, float z1, float y, bool up, const Material& m) {
  if (up) add_quad(scene, {x0, y, z0}, {x0, y, z1}, {x1, y, z1}, {x1, y, z0}, m);
  else add_quad(scene, {x0, y, z0}, {x1, y, z0}, {x1, y, z1}, {x0, y, z1}, m);
}

// A square plane at height y facing up.
inline void add_ground(Scene& scene, float half_size, float y, const Material& m) {
  std::vector<vec3> p = {
      {-half_size, y, -half_size}, {half_size, y, -half_size}, {half_size, y, half_size}, {-half_size, y, half_size}};
  scene.add_mesh(p, {0, 2, 1, 0, 3, 2}, m, "ground");
}

// A street: a ground plane, two buildings and a small bright sign. `wall_base` is the height
// the buildings stand on (below 0: they go through the ground, no gap at its edge).
inline void add_street(Scene& scene, float wall_base = 0) {
  Material ground, wall, sign;
  ground.albedo = vec3(0.3f);
  wall.albedo = vec3(0.6f, 0.5f, 0.4f);
  sign.emission = vec3(20, 5, 2);
  sign.albedo = vec3(0.1f);
  add_ground(scene, 200, 0, ground);
  add_box(scene, vec3(-10, wall_base, -10), vec3(-2, 15, 10), wall);
  add_box(scene, vec3(2, wall_base, -6), vec3(9, 8, 3), wall);
  add_box(scene, vec3(1.5f, 3, 4), vec3(2, 4, 6), sign);
}

// An OBJ ground quad (100 m, facing up) written to a file of this process's temp folder, for
// the code that loads scenes by path.
inline std::string write_ground_obj(const std::string& name) {
  namespace fs = std::filesystem;
  static const fs::path d = scratch_dir("scenes");
  fs::path p = d / name;
  std::ofstream(p) << "v -50 0 -50\nv 50 0 -50\nv 50 0 50\nv -50 0 50\nf 1 3 2\nf 1 4 3\n";
  return p.string();
}

inline Job make_job(Product product, double half_extent, int resolution, std::vector<double> levels, int level,
                    int samples) {
  Job job;
  job.job_id = "test";
  job.zone.name = "test";
  job.zone.x0 = -half_extent;
  job.zone.z0 = -half_extent;
  job.zone.x1 = half_extent;
  job.zone.z1 = half_extent;
  job.zone.resolution = resolution;
  job.zone.levels = std::move(levels);
  job.product = product;
  job.level = level;
  int size = resolution >> level;
  job.tile = {0, 0, size, size};
  job.samples = samples;
  job.seed = 1;
  job.lighting.sky.type = SkySpec::Type::kConstant;
  job.lighting.sky.radiance = vec3(0);
  return job;
}

// The street's lighting: a gradient sky, a sun and a point light, on the 32 x 32 texel zone
// of 32 m with slices at 1, 5 and 12 m.
inline Job street_job(Product product, int samples, float sun_angular_radius = 0) {
  Job job = make_job(product, 16.0, 32, {1, 5, 12}, 0, samples);
  job.lighting.sky.type = SkySpec::Type::kGradient;
  job.lighting.sky.zenith = vec3(0.3f, 0.5f, 1.0f);
  job.lighting.sky.horizon = vec3(0.8f);
  job.lighting.sky.ground = vec3(0.1f);
  Sun sun;
  sun.direction = glm::normalize(vec3(0.4f, 0.7f, -0.5f));
  sun.irradiance = vec3(900, 850, 800);
  sun.angular_radius = sun_angular_radius;
  job.lighting.sun = sun;
  job.lighting.point_lights.push_back({vec3(0, 3, 0), vec3(50)});
  return job;
}

// Mean and standard error of channel c over a tile's texels (texel means are independent).
struct TileMean {
  double mean = 0, standard_error = 0;
};
inline TileMean tile_mean(const TileResult& t, int c = 0) {
  const size_t n = static_cast<size_t>(t.width) * t.height;
  double sum = 0, sum_sq = 0;
  for (size_t i = 0; i < n; ++i) {
    double v = t.value[i * t.channels + c];
    sum += v;
    sum_sq += v * v;
  }
  TileMean m;
  m.mean = sum / n;
  double var = n > 1 ? std::max(0.0, (sum_sq - n * m.mean * m.mean) / (n - 1)) : 0.0;
  m.standard_error = std::sqrt(var / n);
  return m;
}

// The whole level baked as n x n tiles and stitched.
inline TileResult bake_tiled(const Scene& scene, Job job, int n) {
  const int size = job.zone.level_size(job.level);
  TileResult whole;
  whole.width = whole.height = size;
  for (int ty = 0; ty < n; ++ty)
    for (int tx = 0; tx < n; ++tx) {
      job.tile = {tx * size / n, ty * size / n, size / n, size / n};
      TileResult t = bake_tile(scene, job);
      whole.channels = t.channels;
      whole.value.resize(size * size * t.channels);
      whole.variance.resize(size * size * t.channels);
      whole.valid.resize(size * size);
      whole.count.resize(size * size);
      for (int y = 0; y < t.height; ++y)
        for (int x = 0; x < t.width; ++x) {
          size_t dst = static_cast<size_t>(job.tile.y + y) * size + job.tile.x + x, src = y * t.width + x;
          for (int c = 0; c < t.channels; ++c) {
            whole.value[dst * t.channels + c] = t.value[src * t.channels + c];
            whole.variance[dst * t.channels + c] = t.variance[src * t.channels + c];
          }
          whole.valid[dst] = t.valid[src];
          whole.count[dst] = t.count[src];
        }
    }
  return whole;
}

// A spot light at `position` pointing along `direction`, its cone's half-angles in radians.
inline SpotLight spot_light(const vec3& position, const vec3& direction, const vec3& intensity, float outer,
                            float inner) {
  SpotLight spot;
  spot.position = position;
  spot.direction = glm::normalize(direction);
  spot.intensity = intensity;
  spot.cos_outer = std::cos(outer);
  spot.cos_inner = std::cos(inner);
  return spot;
}

// `count` bright 2 m patches on the ground along x from x0, dx apart and alternately z_offset to
// either side, each under a narrow spot light 6 m up: a night street's pools of light.
inline void add_spot_lit_patches(Scene& scene, LightingSpec& lighting, int count, float x0, float dx, float z_offset,
                                 const Material& patch) {
  for (int i = 0; i < count; ++i) {
    const float x = x0 + dx * i, z = (i % 2 ? z_offset : -z_offset);
    add_horizontal(scene, x - 1, x + 1, z - 1, z + 1, 0.01f, /*up=*/true, patch);
    lighting.spot_lights.push_back(spot_light(vec3(x, 6, z), vec3(0, -1, 0), vec3(1500), 0.16f, 0.12f));
  }
}

// A sampler variant at points against a reference estimate (another variant at many more
// samples): the summed luminance of both and its z, the rms of the per-point z, and the summed
// standard error of the variant and of a third estimate at the variant's samples (the baseline).
struct Agreement {
  double sum = 0, reference_sum = 0, z = 0, rms_z = 0, se = 0, baseline_se = 0;
  void print(const char* what) const {
    std::printf(
        "sum of A: %s %.5f, reference %.5f (z %+.2f, rms z per point %.2f); se at equal samples %.5f vs "
        "%.5f (%.2fx)\n",
        what, sum, reference_sum, z, rms_z, se, baseline_se, se / baseline_se);
  }
};

inline Agreement agreement(const std::vector<PointEstimate>& variant, const std::vector<PointEstimate>& reference,
                           const std::vector<PointEstimate>& baseline) {
  Agreement a;
  double se2 = 0, z2 = 0;
  for (size_t i = 0; i < variant.size(); ++i) {
    const double m = luminance(variant[i].mean), r = luminance(reference[i].mean);
    const double s2 =
        std::pow(luminance(variant[i].standard_error), 2) + std::pow(luminance(reference[i].standard_error), 2);
    a.sum += m;
    a.reference_sum += r;
    se2 += s2;
    z2 += (m - r) * (m - r) / s2;
    a.se += luminance(variant[i].standard_error);
    a.baseline_se += luminance(baseline[i].standard_error);
  }
  a.z = (a.sum - a.reference_sum) / std::sqrt(se2);
  a.rms_z = std::sqrt(z2 / variant.size());
  return a;
}

}  // namespace bakefarm::testing
