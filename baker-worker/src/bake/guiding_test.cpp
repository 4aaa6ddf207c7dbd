// Path guiding (guiding.h): the guide's density, the furnace closed form, agreement of the guided
// estimator with the path tracer on a spot-lit night scene (all three validity rules, an open
// shell), its lower noise there, and determinism across tiles and threads.
#include "bake/guiding.h"

#include "bake/bake.h"
#include "bake/estimators.h"
#include "bake/test_scenes.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>

namespace bakefarm {

using testing::add_box;
using testing::add_ground;
using testing::add_horizontal;
using testing::add_quad;
using testing::bake_tiled;
using testing::make_job;
using testing::tile_mean;

namespace {

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

// Night: a dark ground, a 2 m white patch under a narrow spot light, a black sky; the patch's
// bounce is most of the light at the points beside it and a uniform first direction finds it
// rarely. With `shell`, a roofless 6 m room (outward walls) stands beside the patch: the rule
// drops the directions that meet a wall's inside.
void build_night(Scene& scene, bool shell) {
  Material ground, patch, wall;
  ground.albedo = vec3(0.05f);
  patch.albedo = vec3(0.9f);
  wall.albedo = vec3(0.5f);
  add_ground(scene, 30, 0, ground);
  add_horizontal(scene, 5, 7, -1, 1, 0.01f, /*up=*/true, patch);
  if (shell) {
    add_quad(scene, {-3, 0, -3}, {-3, 6, -3}, {3, 6, -3}, {3, 0, -3}, wall);  // -z wall, facing -z
    add_quad(scene, {3, 0, 3}, {3, 6, 3}, {-3, 6, 3}, {-3, 0, 3}, wall);      // +z
    add_quad(scene, {-3, 0, 3}, {-3, 6, 3}, {-3, 6, -3}, {-3, 0, -3}, wall);  // -x
    add_quad(scene, {3, 0, -3}, {3, 6, -3}, {3, 6, 3}, {3, 0, 3}, wall);      // +x
  }
  scene.commit();
}
Job night_job(int samples) {
  Job job = make_job(Product::kIrradiance, 32.0, 64, {1}, 0, samples);  // 1 m texels: 4 m guide cells
  SpotLight spot;
  spot.position = vec3(6, 6, 0);
  spot.direction = vec3(0, -1, 0);
  spot.intensity = vec3(2000);
  spot.cos_outer = std::cos(0.16f);
  spot.cos_inner = std::cos(0.12f);
  job.lighting.spot_lights.push_back(spot);
  return job;
}

struct Comparison {
  double guided = 0, path = 0, z = 0;
  double guided_se = 0, path_se = 0;  // sums over the points of the per-point standard errors
};
// The guided estimate at `samples` against the path tracer at `path_samples` per point.
Comparison compare(const Scene& scene, Job job, const std::vector<vec3>& points, int samples, int path_samples) {
  job.samples = samples;
  job.settings.estimator = "guided";
  const std::vector<PointEstimate> g = estimate_points(scene, job, points, samples);
  job.samples = path_samples;
  job.settings.estimator = "path";
  const std::vector<PointEstimate> p = estimate_points(scene, job, points, path_samples);
  Comparison c;
  double se2 = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    EXPECT_EQ(g[i].valid == 0, p[i].valid == 0);
    c.guided += luminance(g[i].mean);
    c.path += luminance(p[i].mean);
    c.guided_se += luminance(g[i].standard_error);
    c.path_se += luminance(p[i].standard_error);
    se2 += std::pow(luminance(g[i].standard_error), 2) + std::pow(luminance(p[i].standard_error), 2);
  }
  c.z = (c.guided - c.path) / std::sqrt(se2);
  return c;
}

}  // namespace

TEST(Guiding, TheGuideIsADensityAndSamplesItsBins) {
  std::vector<double> w(DirectionGuide::kBins, 0.0);
  w[5] = 3;
  w[200] = 1;
  w[DirectionGuide::kBins - 1] = 4;
  const DirectionGuide g(w);
  EXPECT_FALSE(g.uniform());
  double integral = 0;
  for (int b = 0; b < DirectionGuide::kBins; ++b) {
    // The centre of bin b.
    const int row = b / DirectionGuide::kCols, col = b % DirectionGuide::kCols;
    const float y = -1.0f + 2.0f * (row + 0.5f) / DirectionGuide::kRows;
    const float phi = -kPi + 2.0f * kPi * (col + 0.5f) / DirectionGuide::kCols;
    const float r = std::sqrt(1 - y * y);
    const vec3 d(r * std::cos(phi), y, r * std::sin(phi));
    EXPECT_EQ(DirectionGuide::bin(d), b);
    integral += g.pdf(d) * 4 * M_PI / DirectionGuide::kBins;
  }
  EXPECT_NEAR(integral, 1.0, 1e-5);
  int hits[3] = {0, 0, 0};
  constexpr int kN = 4096;
  for (int i = 0; i < kN; ++i) {
    const Sample2 within = sample_2d(7, 1, static_cast<uint32_t>(i));
    const vec3 d = g.sample((i + 0.5f) / kN, within);
    const int b = DirectionGuide::bin(d);
    ASSERT_TRUE(b == 5 || b == 200 || b == DirectionGuide::kBins - 1) << b;
    ++hits[b == 5 ? 0 : b == 200 ? 1 : 2];
  }
  EXPECT_NEAR(hits[0], kN * 3 / 8.0, 2);
  EXPECT_NEAR(hits[1], kN * 1 / 8.0, 2);
  EXPECT_NEAR(hits[2], kN * 4 / 8.0, 2);
  const DirectionGuide uniform;
  EXPECT_TRUE(uniform.uniform());
  EXPECT_NEAR(uniform.pdf(vec3(0, 1, 0)), 0.25 / M_PI, 1e-7);
}

TEST(Guiding, MatchesTheFurnace) {
  // Closed room of albedo rho emitting Le: A = pi Le / (1 - rho) everywhere, whatever the guide.
  const float rho = 0.8f, le = 1.0f;
  Scene scene;
  Material wall;
  wall.albedo = vec3(rho);
  wall.emission = vec3(le);
  add_box(scene, vec3(-5), vec3(5), wall, /*inward=*/true);
  scene.commit();
  Job job = make_job(Product::kIrradiance, 4.0, 16, {-3, 0, 3}, 1, 64);
  job.settings.estimator = "guided";
  const double expected = M_PI * le / (1.0 - rho);
  TileResult t = bake_tile(scene, job);
  EXPECT_NEAR(tile_mean(t, 0).mean, expected, 0.01 * expected);
}

TEST(Guiding, AgreesWithThePathTracerAtNightWithLessNoise) {
  // Points beside the spot-lit patch, at two heights; the guided and the uniform first direction
  // estimate the same A (z of the summed difference; the path tracer at 16x the samples), the
  // guided one with a third of the noise at equal samples (measured: 0.29x).
  constexpr int kSamples = 4096;
  Scene scene;
  build_night(scene, /*shell=*/false);
  std::vector<vec3> points;
  for (float y : {1.0f, 3.0f})
    for (float x : {-4.0f, 0.0f, 3.0f, 10.0f})
      for (float z : {-2.0f, 3.0f}) points.push_back({x, y, z});
  const Comparison c = compare(scene, night_job(kSamples), points, kSamples, 16 * kSamples);
  std::printf("sum of A: guided %.5f (se %.5f), path at 16x %.5f (se %.5f), z %+.2f\n", c.guided, c.guided_se, c.path,
              c.path_se, c.z);
  EXPECT_LT(std::abs(c.z), 4.0);
  EXPECT_NEAR(c.guided, c.path, 0.1 * c.path);
  const Comparison equal = compare(scene, night_job(kSamples), points, kSamples, kSamples);
  std::printf("at equal samples: se guided %.5f, path %.5f\n", equal.guided_se, equal.path_se);
  EXPECT_LT(equal.guided_se, 0.5 * equal.path_se);
}

TEST(Guiding, AgreesWithThePathTracerInAnOpenShellUnderEveryRule) {
  // The room's inside: a guided direction counts only where the rule keeps it, for every sample.
  constexpr int kSamples = 4096;
  Scene scene;
  build_night(scene, /*shell=*/true);
  std::vector<vec3> points;
  for (float y : {1.0f, 4.0f})
    for (float x : {-2.0f, 2.2f})
      for (float z : {-1.5f, 1.8f}) points.push_back({x, y, z});
  points.push_back({9, 2, 0});  // outside, every direction kept
  for (ValidityRule rule : {ValidityRule::kPaired, ValidityRule::kTwoSided, ValidityRule::kWOnly}) {
    Job job = night_job(kSamples);
    job.settings.validity = rule;
    const Comparison c = compare(scene, job, points, 4 * kSamples, 16 * kSamples);
    std::printf("rule %d: sum of A guided %.5f, path %.5f (%+.2f %%, z %+.2f)\n", static_cast<int>(rule), c.guided,
                c.path, 100 * (c.guided - c.path) / c.path, c.z);
    EXPECT_LT(std::abs(c.z), 4.0) << static_cast<int>(rule);
  }
}

TEST(Guiding, DeterministicAcrossTilesAndThreads) {
  Scene scene;
  build_night(scene, /*shell=*/true);
  Job job = make_job(Product::kIrradiance, 8.0, 16, {1, 3}, 0, 64);
  job.lighting = night_job(64).lighting;
  job.settings.estimator = "guided";
  TileResult one, four, threads1;
  {
    ThreadSetup t(2);
    one = bake_tiled(scene, job, 1);
    four = bake_tiled(scene, job, 4);
  }
  {
    ThreadSetup t(1);
    threads1 = bake_tiled(scene, job, 2);
  }
  EXPECT_TRUE(same_bits(one.value, four.value));
  EXPECT_TRUE(same_bits(one.value, threads1.value));
  EXPECT_TRUE(same_bits(one.variance, threads1.variance));
  EXPECT_TRUE(same_bits(one.count, four.count));
}

}  // namespace bakefarm
