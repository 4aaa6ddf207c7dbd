// Closed forms against the baker's sampled estimates.
#include "bake/bake.h"
#include "bake/integrators.h"
#include "bake/test_scenes.h"
#include "util/scratch_dir.h"

#include <gtest/gtest.h>

#include <cstdio>

namespace bakefarm {

using testing::add_box;
using testing::add_ground;
using testing::make_job;
using testing::tile_mean;

namespace {

// Solid angle of the rectangle [x0,x1] x [z0,z1] in a plane at depth h below the point (0,0):
// sum of corner rectangles, each atan(ab / (h sqrt(h^2 + a^2 + b^2))).
double rectangle_solid_angle(double x0, double x1, double z0, double z1, double h) {
  auto corner = [h](double a, double b) {
    double s = (a < 0 ? -1 : 1) * (b < 0 ? -1 : 1);
    a = std::abs(a);
    b = std::abs(b);
    return s * std::atan(a * b / (h * std::sqrt(h * h + a * a + b * b)));
  };
  return corner(x1, z1) - corner(x0, z1) - corner(x1, z0) + corner(x0, z0);
}

}  // namespace

TEST(Irradiance, SunlitPlaneMatchesClosedFormAtEveryLevel) {
  // A = rho E sin(elevation) / 2 for an infinite plane; the finite plane sees Omega < 2 pi:
  // A = (rho E sin(el) / pi) * Omega / 4.
  const float rho = 0.6f, irradiance = 1000.0f, elevation = 30.0f * kPi / 180.0f;
  const float half = 20000.0f;
  Scene scene;
  Material ground;
  ground.albedo = vec3(rho);
  add_ground(scene, half, 0.0f, ground);
  scene.commit();
  std::vector<double> levels = {1, 3, 6, 10, 16, 25, 40, 70, 120};
  for (int level = 0; level < static_cast<int>(levels.size()); ++level) {
    Job job = make_job(Product::kIrradiance, 32.0, 256, levels, level, 64);
    const int side = std::min(16, 256 >> level);
    job.tile = {0, 0, side, side};
    job.samples = 16384 / (side * side);  // the same 16384 samples at every level
    Sun sun;
    sun.direction = vec3(0, std::sin(elevation), -std::cos(elevation));
    sun.irradiance = vec3(irradiance);
    job.lighting.sun = sun;
    TileResult t = bake_tile(scene, job);
    double h = levels[level];
    double omega = rectangle_solid_angle(-half, half, -half, half, h);
    double expected = rho * irradiance * std::sin(elevation) / M_PI * omega / 4.0;
    double infinite = rho * irradiance * std::sin(elevation) / 2.0;
    EXPECT_LT(std::abs(expected - infinite) / infinite, 0.01);
    testing::TileMean m = tile_mean(t, 1);
    std::printf("sunlit plane h=%5.1f m: A=%.4f expected %.4f (rel. error %+.2e, bound 1e-2)\n", h, m.mean, expected,
                (m.mean - expected) / expected);
    EXPECT_NEAR(m.mean, expected, 0.01 * expected) << "level " << level << " h " << h;
    for (float v : t.valid) EXPECT_EQ(v, 1.0f);
  }
}

TEST(Irradiance, FurnaceMatchesClosedForm) {
  // A closed room of albedo rho emitting Le: L = Le / (1 - rho) everywhere, A = pi Le / (1 - rho).
  const float rho = 0.8f, le = 1.0f;
  Scene scene;
  Material wall;
  wall.albedo = vec3(rho);
  wall.emission = vec3(le);
  add_box(scene, vec3(-5), vec3(5), wall, /*inward=*/true);
  scene.commit();
  const double expected = M_PI * le / (1.0 - rho);
  for (int level = 0; level < 3; ++level) {
    Job job = make_job(Product::kIrradiance, 4.0, 16, {-3, 0, 3}, level, 256);
    TileResult t = bake_tile(scene, job);
    testing::TileMean m = tile_mean(t, 0);
    std::printf("furnace level %d: A=%.4f expected %.4f (rel. error %+.2e, %.1f standard errors)\n", level, m.mean,
                expected, (m.mean - expected) / expected, (m.mean - expected) / m.standard_error);
    EXPECT_NEAR(m.mean, expected, 0.01 * expected) << "level " << level;
    EXPECT_LT(std::abs(m.mean - expected), 4 * m.standard_error + 1e-3 * expected);
  }
}

TEST(Irradiance, DirectSunIsExcludedUnlessAsked) {
  // Black ground, sun only: the bake sees nothing by default and E/4 with include_direct.
  Scene scene;
  Material black;
  black.albedo = vec3(0);
  add_ground(scene, 1000, 0, black);
  scene.commit();
  Job job = make_job(Product::kIrradiance, 8.0, 8, {2}, 0, 16);
  Sun sun;
  sun.direction = glm::normalize(vec3(1, 1, 0));
  sun.irradiance = vec3(800);
  job.lighting.sun = sun;
  EXPECT_EQ(tile_mean(bake_tile(scene, job)).mean, 0.0);
  job.settings.include_direct = true;
  EXPECT_NEAR(tile_mean(bake_tile(scene, job)).mean, 200.0, 1e-3);
}

TEST(Ao, OneInOpenSkyZeroInsideAClosedRoom) {
  Scene open;
  add_ground(open, 1000, 0, Material{});
  open.commit();
  Job job = make_job(Product::kAo, 16.0, 8, {120}, 0, 64);
  job.settings.ao_radius = 10;
  TileResult t = bake_tile(open, job);
  for (float v : t.value) EXPECT_EQ(v, 1.0f);

  Scene room;
  add_box(room, vec3(-2), vec3(2), Material{}, /*inward=*/true);
  room.commit();
  Job inside = make_job(Product::kAo, 1.0, 8, {0}, 0, 64);
  inside.settings.ao_radius = 10;
  TileResult r = bake_tile(room, inside);
  for (size_t i = 0; i < r.valid.size(); ++i) {
    EXPECT_EQ(r.valid[i], 1.0f);
    EXPECT_EQ(r.value[i], 0.0f);
  }
}

TEST(Height, BoxHeightIsExactToOneCentimetre) {
  Scene scene;
  add_ground(scene, 100, 0, Material{});
  add_box(scene, vec3(-2, 0, -2), vec3(2, 7.3f, 2), Material{});
  scene.commit();
  Job job = make_job(Product::kHeight, 8.0, 16, {1}, 0, 16);  // 1 m texels
  TileResult t = bake_tile(scene, job);
  for (int y = 0; y < 16; ++y)
    for (int x = 0; x < 16; ++x) {
      float v = t.value[y * 16 + x];
      bool on_box = x >= 6 && x < 10 && y >= 6 && y < 10;
      EXPECT_NEAR(v, on_box ? 7.3f : 0.0f, 0.01f) << x << "," << y;
      EXPECT_EQ(t.valid[y * 16 + x], 1.0f);
    }
}

TEST(Validity, LevelInsideABuildingIsAllInvalidAndFinite) {
  Scene scene;
  add_box(scene, vec3(-50, 0, -50), vec3(50, 20, 50), Material{});
  scene.commit();
  Job job = make_job(Product::kIrradiance, 8.0, 8, {10}, 0, 16);
  job.lighting.sky.radiance = vec3(1);
  TileResult t = bake_tile(scene, job);
  for (float v : t.valid) EXPECT_EQ(v, 0.0f);
  for (float v : t.value) EXPECT_EQ(v, 0.0f);
}

TEST(Validity, EmptySceneSeesTheSky) {
  Scene scene;
  scene.commit();
  Job job = make_job(Product::kIrradiance, 8.0, 8, {10}, 0, 64);
  job.lighting.sky.radiance = vec3(2);
  TileResult t = bake_tile(scene, job);
  // A = (1/4) * 4 pi * L = pi L.
  EXPECT_NEAR(tile_mean(t).mean, M_PI * 2, 1e-4);
  Job height = make_job(Product::kHeight, 8.0, 8, {10}, 0, 4);
  TileResult h = bake_tile(scene, height);
  for (float v : h.value) EXPECT_EQ(v, HeightIntegrator::kNoGeometry);
}

}  // namespace bakefarm

namespace bakefarm {

TEST(Validity, TerrainThroughABuildingDoesNotMakeItsInsideValid) {
  // Terrain at y = 0 runs through a closed building; a slice at 1 m inside the building must be
  // invalid although every downward sample ray sees the terrain's front face.
  Scene scene;
  add_ground(scene, 100, 0, Material{});
  add_box(scene, vec3(-20, -1, -20), vec3(20, 30, 20), Material{});
  scene.commit();
  Job job = make_job(Product::kIrradiance, 8.0, 8, {1}, 0, 64);
  job.lighting.sky.radiance = vec3(1);
  TileResult t = bake_tile(scene, job);
  for (float v : t.valid) EXPECT_EQ(v, 0.0f);
  job.product = Product::kAo;
  TileResult ao = bake_tile(scene, job);
  for (float v : ao.valid) EXPECT_EQ(v, 0.0f);
}

}  // namespace bakefarm

namespace bakefarm {

TEST(Validity, InsideTouchingSolidsIsInvalid) {
  // Two boxes sharing a wall at x = 0 (coplanar opposite faces), terrain through both.
  Scene scene;
  add_ground(scene, 100, 0, Material{});
  add_box(scene, vec3(-10, -1, -10), vec3(0, 20, 10), Material{});
  add_box(scene, vec3(0, -1, -10), vec3(10, 30, 10), Material{});
  add_box(scene, vec3(-10, 20, -10), vec3(0, 25, 10), Material{});  // stacked on the first
  scene.commit();
  Job job = make_job(Product::kIrradiance, 8.0, 8, {1, 19.5}, 0, 256);
  job.lighting.sky.radiance = vec3(1);
  for (int level = 0; level < 2; ++level) {
    job.level = level;
    job.tile = {0, 0, 8 >> level, 8 >> level};
    TileResult t = bake_tile(scene, job);
    for (float v : t.valid) EXPECT_EQ(v, 0.0f) << "level " << level;
  }
}

}  // namespace bakefarm

#include <OpenImageIO/imageio.h>

#include <filesystem>

namespace bakefarm {
namespace {

// Estimates of A at points by the path integrator with independent random streams (so the
// per-sample variance over n is an honest squared standard error of each point's mean).
struct PointsEstimate {
  std::vector<double> mean, se2;
  double sample_variance = 0;  // per-sample variance of the luminance, averaged over the points
};

PointsEstimate estimate_at(const Scene& scene, const Job& job, const std::vector<vec3>& points, int samples) {
  Sky sky(job.lighting.sky);
  IrradianceIntegrator integrator(scene, job.lighting, sky, job.settings);
  PointsEstimate out;
  for (size_t i = 0; i < points.size(); ++i) {
    double sum = 0, sq = 0;
    int valid = 0;
    for (int s = 0; s < samples; ++s) {
      SampleStream stream(hash_combine(77, i), static_cast<uint32_t>(s), /*random=*/true);
      SampleValue v = integrator.sample(points[i], stream);
      if (!v.valid) continue;
      double l = luminance(v.value);
      sum += l;
      sq += l * l;
      ++valid;
    }
    double m = sum / valid, var = std::max(0.0, (sq - valid * m * m) / (valid - 1));
    out.mean.push_back(m);
    out.se2.push_back(var / valid);
    out.sample_variance += var / points.size();
  }
  return out;
}

// Next-event estimation on and off agree within their standard errors (z of the summed
// differences over the points), and NEE has at most `variance_ratio` of the per-sample variance.
void expect_same_light_less_noise(const Scene& scene, Job job, const std::vector<vec3>& points, int samples,
                                  double variance_ratio, const char* what) {
  job.settings.sample_emitters = true;
  PointsEstimate nee = estimate_at(scene, job, points, samples);
  job.settings.sample_emitters = false;
  PointsEstimate plain = estimate_at(scene, job, points, samples);
  double d = 0, se2 = 0, total = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    d += nee.mean[i] - plain.mean[i];
    se2 += nee.se2[i] + plain.se2[i];
    total += plain.mean[i];
  }
  const double z = d / std::sqrt(se2);
  std::printf("%s: mean A %.4f with NEE, %.4f without (z %+.2f); per-sample variance %.4g vs %.4g (ratio %.4f)\n", what,
              (total + d) / points.size(), total / points.size(), z, nee.sample_variance, plain.sample_variance,
              nee.sample_variance / plain.sample_variance);
  EXPECT_LT(std::abs(z), 4.0) << what;
  EXPECT_LT(nee.sample_variance, variance_ratio * plain.sample_variance) << what;
}

std::vector<vec3> points_in(const vec3& lo, const vec3& hi, int n) {
  std::vector<vec3> p;
  for (int i = 0; i < n; ++i) {
    Sample2 a = sample_2d(123, 0, i), b = sample_2d(123, 1, i);
    p.push_back(lo + (hi - lo) * vec3(a.u0, b.u0, a.u1));
  }
  return p;
}

}  // namespace

TEST(Irradiance, EmissiveRoomNextEventAgreesWithChanceHitsAndIsFarLessNoisy) {
  // A closed grey room lit only by a small bright panel on its ceiling: the night case.
  Scene scene;
  Material wall, panel;
  wall.albedo = vec3(0.6f, 0.55f, 0.5f);
  panel.albedo = vec3(0.2f);
  panel.emission = vec3(400, 300, 200);
  add_box(scene, vec3(-5, 0, -5), vec3(5, 4, 5), wall, /*inward=*/true);
  std::vector<vec3> quad = {
      {-0.25f, 3.99f, -0.25f}, {0.25f, 3.99f, -0.25f}, {0.25f, 3.99f, 0.25f}, {-0.25f, 3.99f, 0.25f}};
  scene.add_mesh(quad, {0, 1, 2, 0, 2, 3}, panel, "panel");  // facing down
  scene.commit();
  Job job = make_job(Product::kIrradiance, 5.0, 8, {1}, 0, 1);
  expect_same_light_less_noise(scene, job, points_in(vec3(-4, 0.5f, -4), vec3(4, 3.5f, 4), 48), 2048, 0.1,
                               "emissive room");
  // A bright sky outside (the room is closed: it sees none of it) makes the emitters' share of
  // the power small: they are then sampled at a tenth of the vertices, still unbiased.
  job.lighting.sky.radiance = vec3(1000);
  {
    Sky sky(job.lighting.sky);
    IrradianceIntegrator integrator(scene, job.lighting, sky, job.settings);
    EXPECT_EQ(integrator.emitter_share(), IrradianceIntegrator::kMinEmitterShare);
  }
  expect_same_light_less_noise(scene, job, points_in(vec3(-4, 0.5f, -4), vec3(4, 3.5f, 4), 48), 2048, 0.1,
                               "emissive room, emitters at a tenth of the vertices");
}

TEST(Irradiance, WithoutEmittersOrEnvmapNextEventChangesNoBit) {
  // The settings switch draws no numbers and traces no rays where there is nothing to sample.
  Scene scene;
  add_ground(scene, 100, 0, Material{});
  add_box(scene, vec3(-3, 0, -3), vec3(3, 6, 3), Material{});
  scene.commit();
  Job job = testing::street_job(Product::kIrradiance, 1);
  Sky sky(job.lighting.sky);
  job.settings.sample_emitters = true;
  IrradianceIntegrator on(scene, job.lighting, sky, job.settings);
  job.settings.sample_emitters = false;
  IrradianceIntegrator off(scene, job.lighting, sky, job.settings);
  EXPECT_FALSE(on.samples_emitters() || on.samples_sky());
  for (uint32_t s = 0; s < 256; ++s) {
    SampleStream a(9, s), b(9, s);
    SampleValue va = on.sample(vec3(5, 2, 1), a), vb = off.sample(vec3(5, 2, 1), b);
    EXPECT_EQ(va.valid, vb.valid);
    EXPECT_EQ(va.value, vb.value);
  }
}

namespace {
// A lat-long EXR of a dim sky with a small bright sun (4 x 4 texels) 40 degrees up in the south-west.
std::string write_sun_sky(int width, int height) {
  namespace fs = std::filesystem;
  static const fs::path dir = scratch_dir("integrators");
  std::string path = (dir / "sunsky.exr").string();
  std::vector<float> px(static_cast<size_t>(width) * height * 3);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      float* p = &px[(static_cast<size_t>(y) * width + x) * 3];
      bool sun = x / 4 == width * 5 / 32 && y / 4 == height * 5 / 72;
      p[0] = sun ? 1000.0f : 0.4f;
      p[1] = sun ? 950.0f : 0.6f;
      p[2] = sun ? 850.0f : 1.0f;
      if (y >= height / 2) p[0] = p[1] = p[2] = 0.1f;  // below the horizon
    }
  auto out = OIIO::ImageOutput::create(path);
  OIIO::ImageSpec spec(width, height, 3, OIIO::TypeDesc::FLOAT);
  EXPECT_TRUE(out && out->open(path, spec) && out->write_image(OIIO::TypeDesc::FLOAT, px.data()) && out->close());
  return path;
}
}  // namespace

TEST(Irradiance, EnvmapSunNextEventAgreesWithChanceHitsAndIsFarLessNoisy) {
  // Ground and two buildings under an HDR sky whose sun is one texel of the map.
  Scene scene;
  Material ground, wall;
  ground.albedo = vec3(0.3f);
  wall.albedo = vec3(0.6f, 0.5f, 0.4f);
  add_ground(scene, 200, 0, ground);
  add_box(scene, vec3(-10, 0, -10), vec3(-2, 15, 10), wall);
  add_box(scene, vec3(2, 0, -6), vec3(9, 8, 3), wall);
  scene.commit();
  Job job = make_job(Product::kIrradiance, 16.0, 8, {1}, 0, 1);
  job.lighting.sky.type = SkySpec::Type::kEnvmap;
  job.lighting.sky.envmap_path = write_sun_sky(256, 128);
  expect_same_light_less_noise(scene, job, points_in(vec3(-1.5f, 0.5f, -12), vec3(1.5f, 12, 12), 48), 4096, 0.2,
                               "envmap sun");
}

}  // namespace bakefarm
