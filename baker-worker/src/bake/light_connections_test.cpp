// Light connections (integrators.h, settings.light_connections): on a night street of spot-lit
// patches, and on one lit by signs on a facade, the path tracer with them agrees with the path
// tracer without, point by point, with far less noise; they add nothing inside solids, and
// nothing where no local light or emitter shines.
#include "bake/estimators.h"
#include "bake/integrators.h"
#include "bake/test_scenes.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>

namespace bakefarm {
namespace {

using testing::add_box;
using testing::add_ground;
using testing::add_horizontal;
using testing::make_job;

// A dark ground with bright patches under six narrow spot lights, a closed building between
// them (its walls lit by an upward spot) and two dim point lights: most of the light at a point
// is a patch it finds only by chance.
Job night_street(Scene& scene) {
  Material ground, patch, wall;
  ground.albedo = vec3(0.1f);
  patch.albedo = vec3(0.8f);
  wall.albedo = vec3(0.5f, 0.45f, 0.4f);
  add_ground(scene, 40, 0, ground);
  add_box(scene, vec3(-3, 0, 6), vec3(3, 8, 10), wall);
  Job job = make_job(Product::kIrradiance, 32.0, 64, {1}, 0, 4096);
  for (int i = 0; i < 6; ++i) {
    const float x = -20.0f + 8 * i, z = (i % 2 ? 3.0f : -3.0f);
    add_horizontal(scene, x - 1, x + 1, z - 1, z + 1, 0.01f, /*up=*/true, patch);
    SpotLight spot;
    spot.position = vec3(x, 6, z);
    spot.direction = vec3(0, -1, 0);
    spot.intensity = vec3(1500);
    spot.cos_outer = std::cos(0.16f);
    spot.cos_inner = std::cos(0.12f);
    job.lighting.spot_lights.push_back(spot);
  }
  SpotLight facade;
  facade.position = vec3(0, 0.5f, 3);
  facade.direction = glm::normalize(vec3(0, 1, 1));
  facade.intensity = vec3(400, 300, 200);
  facade.cos_outer = std::cos(0.5f);
  facade.cos_inner = std::cos(0.3f);
  job.lighting.spot_lights.push_back(facade);
  job.lighting.point_lights = {{vec3(-12, 4, 0), vec3(20)}, {vec3(14, 4, 0), vec3(20, 15, 10)}};
  job.settings.lights_by_contribution = true;
  scene.commit();
  return job;
}

std::vector<PointEstimate> run(const Scene& scene, Job job, const std::vector<vec3>& points, int samples,
                               bool connections) {
  job.samples = samples;
  job.settings.light_connections = connections;
  return estimate_points(scene, job, points, samples);
}

}  // namespace

TEST(LightConnections, AgreeWithThePathTracerAtNightWithFarLessNoise) {
  Scene scene;
  const Job job = night_street(scene);
  std::vector<vec3> points;
  for (float x : {-20.0f, -9.0f, 0.0f, 5.0f, 17.0f})
    for (float z : {-5.0f, 1.0f, 4.5f}) points.push_back({x, 1.5f, z});
  const std::vector<PointEstimate> with = run(scene, job, points, 4096, true),
                                   without = run(scene, job, points, 4096, false),
                                   reference = run(scene, job, points, 262144, false);
  double a = 0, b = 0, se_with = 0, se_without = 0, se2 = 0, z2 = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    const double m = luminance(with[i].mean), r = luminance(reference[i].mean);
    const double s2 =
        std::pow(luminance(with[i].standard_error), 2) + std::pow(luminance(reference[i].standard_error), 2);
    a += m;
    b += r;
    se2 += s2;
    z2 += (m - r) * (m - r) / s2;
    se_with += luminance(with[i].standard_error);
    se_without += luminance(without[i].standard_error);
  }
  const double z = (a - b) / std::sqrt(se2), rms_z = std::sqrt(z2 / points.size());
  std::printf(
      "sum of A: connected %.5f, path tracer at 64x %.5f (z %+.2f, rms z per point %.2f); se at equal "
      "samples %.5f vs %.5f (%.2fx)\n",
      a, b, z, rms_z, se_with, se_without, se_with / se_without);
  EXPECT_LT(std::abs(z), 4.0);
  EXPECT_LT(rms_z, 1.6);
  EXPECT_LT(se_with, 0.5 * se_without);
}

TEST(LightConnections, OfEmittersAgreeWithThePathTracerWithLessNoise) {
  // A facade with small bright signs on it over a dark street: the wall and pavement beside a
  // sign are bright patches a point finds only by chance.
  Scene scene;
  Material ground, wall, sign;
  ground.albedo = vec3(0.3f);
  wall.albedo = vec3(0.6f, 0.55f, 0.5f);
  add_ground(scene, 40, 0, ground);
  add_box(scene, vec3(-30, 0, 4), vec3(30, 12, 10), wall);
  for (int i = 0; i < 5; ++i) {
    sign.emission = vec3(30.0f, 12.0f + 4 * i, 6);
    sign.albedo = vec3(0.1f);
    const float x = -24.0f + 12 * i;
    add_box(scene, vec3(x - 0.6f, 2.5f, 3.6f), vec3(x + 0.6f, 3.1f, 4.0f), sign);
  }
  scene.commit();
  Job job = make_job(Product::kIrradiance, 32.0, 64, {1}, 0, 4096);
  job.settings.emitters_by_contribution = true;
  // And a spot light's pool on the pavement: a sample connects a light or an emitter, half each.
  SpotLight spot;
  spot.position = vec3(-8, 7, 0);
  spot.direction = vec3(0, -1, 0);
  spot.intensity = vec3(900);
  spot.cos_outer = std::cos(0.2f);
  spot.cos_inner = std::cos(0.15f);
  job.lighting.spot_lights.push_back(spot);
  job.settings.lights_by_contribution = true;
  std::vector<vec3> points;
  for (float x : {-24.0f, -13.0f, -5.0f, 6.0f, 19.0f})
    for (float z : {-3.0f, 1.0f, 3.0f}) points.push_back({x, 1.5f, z});
  const std::vector<PointEstimate> with = run(scene, job, points, 4096, true),
                                   without = run(scene, job, points, 4096, false),
                                   reference = run(scene, job, points, 262144, false);
  double a = 0, b = 0, se_with = 0, se_without = 0, se2 = 0, z2 = 0;
  for (size_t i = 0; i < points.size(); ++i) {
    const double m = luminance(with[i].mean), r = luminance(reference[i].mean);
    const double s2 =
        std::pow(luminance(with[i].standard_error), 2) + std::pow(luminance(reference[i].standard_error), 2);
    a += m;
    b += r;
    se2 += s2;
    z2 += (m - r) * (m - r) / s2;
    se_with += luminance(with[i].standard_error);
    se_without += luminance(without[i].standard_error);
  }
  const double z = (a - b) / std::sqrt(se2), rms_z = std::sqrt(z2 / points.size());
  std::printf(
      "sum of A: connected %.5f, path tracer at 64x %.5f (z %+.2f, rms z per point %.2f); se at equal "
      "samples %.5f vs %.5f (%.2fx)\n",
      a, b, z, rms_z, se_with, se_without, se_with / se_without);
  EXPECT_LT(std::abs(z), 4.0);
  // The path tracer's own estimate is heavy-tailed here: at (6, 1.5, 1) its 262,144 samples read
  // 0.2606 +- 0.0019 where 4,194,304 read 0.2560 +- 0.0006 and the connections at 262,144 0.2555
  // +- 0.0003; per point, its stated errors are too small by up to 1.5x.
  EXPECT_LT(rms_z, 2.0);
  EXPECT_LT(se_with, 0.5 * se_without);
}

TEST(LightConnections, AddNothingInsideSolidsOrWithoutLocalLights) {
  Scene scene;
  Job job = night_street(scene);
  // Inside the building: no sample is valid, and no connection reaches the point.
  const std::vector<vec3> inside = {{0, 4, 8}, {-2, 1, 7}};
  for (const PointEstimate& e : run(scene, job, inside, 256, true)) {
    EXPECT_EQ(e.valid, 0);
    EXPECT_EQ(max_component(e.mean), 0.0f);
  }
  // By day (a sun, no local lights) the setting changes no bit.
  job.lighting.spot_lights.clear();
  job.lighting.point_lights.clear();
  job.lighting.sun = Sun{glm::normalize(vec3(0.3f, 1, 0.2f)), vec3(500), 0};
  const std::vector<vec3> points = {{-9, 1.5f, 1}, {5, 1.5f, 4.5f}};
  const std::vector<PointEstimate> on = run(scene, job, points, 256, true), off = run(scene, job, points, 256, false);
  for (size_t i = 0; i < points.size(); ++i) {
    EXPECT_EQ(std::memcmp(&on[i].mean, &off[i].mean, sizeof(vec3)), 0);
    EXPECT_EQ(std::memcmp(&on[i].standard_error, &off[i].standard_error, sizeof(vec3)), 0);
  }
}

}  // namespace bakefarm
