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
  testing::add_spot_lit_patches(scene, job.lighting, 6, -20.0f, 8.0f, 3.0f, patch);
  job.lighting.spot_lights.push_back(
      testing::spot_light(vec3(0, 0.5f, 3), vec3(0, 1, 1), vec3(400, 300, 200), 0.5f, 0.3f));  // the facade
  job.lighting.point_lights = {{vec3(-12, 4, 0), vec3(20)}, {vec3(14, 4, 0), vec3(20, 15, 10)}};
  job.settings.lights_by_contribution = true;
  scene.commit();
  return job;
}

std::vector<PointEstimate> run(const Scene& scene, Job job, const std::vector<vec3>& points, int samples,
                               bool connections, int connected_vertices = 0) {
  job.samples = samples;
  job.settings.light_connections = connections;
  job.settings.connected_vertices = connected_vertices;
  return estimate_points(scene, job, points, samples);
}

std::vector<vec3> street_points(std::initializer_list<float> xs, std::initializer_list<float> zs) {
  std::vector<vec3> points;
  for (float x : xs)
    for (float z : zs) points.push_back({x, 1.5f, z});
  return points;
}

// Points at 1.5 m over the street (x by z), 4,096 samples with connections against the path
// tracer at 64x the samples; the baseline the path tracer at 4,096.
testing::Agreement connected_against_path(const Scene& scene, const Job& job, std::initializer_list<float> xs,
                                          std::initializer_list<float> zs) {
  const std::vector<vec3> points = street_points(xs, zs);
  const testing::Agreement a =
      testing::agreement(run(scene, job, points, 4096, true), run(scene, job, points, 262144, false),
                         run(scene, job, points, 4096, false));
  a.print("connected (reference: the path tracer at 64x)");
  return a;
}

// The same with connections to the path's vertices too, 16,384 samples against the connections to p alone
// at 16x the samples (checked against the path tracer above; the path tracer's own estimate of
// light over two bounces is too noisy here to bound a bias of a few per cent); the baseline the
// connections to p at 16,384. At 4,096 both read a few per cent low at some points (a heavy
// tail); at 65,536 against 1,048,576: z +0.07 and -0.30, rms z 1.11 and 0.97.
testing::Agreement vertices_against_connected(const Scene& scene, const Job& job, const std::vector<vec3>& points,
                                              int connected_vertices) {
  const testing::Agreement a =
      testing::agreement(run(scene, job, points, 16384, true, connected_vertices),
                         run(scene, job, points, 262144, true), run(scene, job, points, 16384, true));
  std::printf("connected vertices %d: ", connected_vertices);
  a.print("(reference and baseline: connections to p alone, 16x and 1x the samples)");
  return a;
}

// A courtyard lit only over two bounces: spot-lit pools on the pavement of a street behind a
// wall, seen from the points through the light the opposite facade throws back.
Job courtyard(Scene& scene, bool signs) {
  Material ground, patch, wall, sign;
  ground.albedo = vec3(0.2f);
  patch.albedo = vec3(0.8f);
  wall.albedo = vec3(0.6f, 0.55f, 0.5f);
  add_ground(scene, 40, 0, ground);
  add_box(scene, vec3(-20, 0, 0), vec3(20, 2.5f, 0.5f), wall);  // the low wall between
  add_box(scene, vec3(-20, 0, 8), vec3(20, 12, 12), wall);      // the facade beyond the street
  Job job = make_job(Product::kIrradiance, 32.0, 64, {1}, 0, 4096);
  for (int i = 0; i < 4; ++i) {
    const float x = -15.0f + 10 * i;
    add_horizontal(scene, x - 3.5f, x + 3.5f, 1.0f, 8.0f, 0.005f, /*up=*/true, patch);
    job.lighting.spot_lights.push_back(
        testing::spot_light(vec3(x, 6, 4.5f), vec3(0, -1, 0), vec3(600, 500, 400), 0.6f, 0.5f));
  }
  if (signs) {
    sign.emission = vec3(30.0f, 14.0f, 6);
    sign.albedo = vec3(0.1f);
    for (float x : {-10.0f, 10.0f}) add_box(scene, vec3(x - 0.6f, 0.3f, 7.6f), vec3(x + 0.6f, 0.8f, 8.0f), sign);
    job.settings.emitters_by_contribution = true;
  }
  job.settings.lights_by_contribution = true;
  scene.commit();
  return job;
}

// The courtyard's points with the light's point connected to the path's first `vertices`
// surface points: the same light as the connections to p alone, with less noise.
void expect_vertices_agree(bool signs, int vertices) {
  Scene scene;
  const Job job = courtyard(scene, signs);
  const testing::Agreement a =
      vertices_against_connected(scene, job, street_points({-12, -4, 3, 11}, {-6, -3, -1}), vertices);
  EXPECT_LT(std::abs(a.z), 4.0);
  EXPECT_LT(a.rms_z, 1.6);
  EXPECT_LT(a.se, 0.8 * a.baseline_se);
}

}  // namespace

TEST(LightConnections, AgreeWithThePathTracerAtNightWithFarLessNoise) {
  Scene scene;
  const Job job = night_street(scene);
  const testing::Agreement a = connected_against_path(scene, job, {-20, -9, 0, 5, 17}, {-5, 1, 4.5f});
  EXPECT_LT(std::abs(a.z), 4.0);
  EXPECT_LT(a.rms_z, 1.6);
  EXPECT_LT(a.se, 0.5 * a.baseline_se);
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
  job.lighting.spot_lights.push_back(testing::spot_light(vec3(-8, 7, 0), vec3(0, -1, 0), vec3(900), 0.2f, 0.15f));
  job.settings.lights_by_contribution = true;
  const testing::Agreement a = connected_against_path(scene, job, {-24, -13, -5, 6, 19}, {-3, 1, 3});
  EXPECT_LT(std::abs(a.z), 4.0);
  // The path tracer's own estimate is heavy-tailed here: with the signs alone, at (6, 1.5, 1) its
  // 262,144 samples read 0.2606 +- 0.0019 where 4,194,304 read 0.2560 +- 0.0006 and the
  // connections at 262,144 0.2555 +- 0.0003; per point, its stated errors are too small by up to
  // 1.5x.
  EXPECT_LT(a.rms_z, 2.0);
  EXPECT_LT(a.se, 0.5 * a.baseline_se);
}

TEST(LightConnections, ToThePathsVerticesAgreeWhereLightComesOverTwoBounces) {
  for (int vertices : {1, 2, 3}) expect_vertices_agree(false, vertices);
}

TEST(LightConnections, ToThePathsVerticesOfEmittersAgree) {
  // Signs low on the facade beyond the wall: a sample connects a spot or a sign, half each.
  expect_vertices_agree(true, 3);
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
  const std::vector<PointEstimate> on = run(scene, job, points, 256, true, kMaxConnectedVertices),
                                   off = run(scene, job, points, 256, false);
  for (size_t i = 0; i < points.size(); ++i) {
    EXPECT_EQ(std::memcmp(&on[i].mean, &off[i].mean, sizeof(vec3)), 0);
    EXPECT_EQ(std::memcmp(&on[i].standard_error, &off[i].standard_error, sizeof(vec3)), 0);
  }
}

}  // namespace bakefarm
