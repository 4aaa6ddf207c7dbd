// The local light of a vertex chosen by its contribution (light_pick.h): the choice follows the
// contributions, and on a night street of many lights the path tracer with it agrees with the
// path tracer picking by power, with less noise. The same for emissive triangles chosen by their
// cluster's distance (lights.h, EmissiveTriangles::sample_near).
#include "bake/light_pick.h"

#include "bake/estimators.h"
#include "bake/test_scenes.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

namespace bakefarm {

using testing::add_box;
using testing::add_ground;
using testing::add_horizontal;
using testing::make_job;

TEST(LightPick, ChoosesInProportionToTheContributionAndSkipsLightsThatCannotReach) {
  LightingSpec spec;
  spec.point_lights.push_back({vec3(0, 2, 0), vec3(4)});     // 1 W/m^2 overhead
  spec.point_lights.push_back({vec3(0, 1, 0), vec3(3)});     // 3 W/m^2 overhead
  spec.point_lights.push_back({vec3(0, -1, 0), vec3(100)});  // below the surface: none
  const LocalLights lights(spec);
  const vec3 x(0), n(0, 1, 0);
  int chosen[3] = {0, 0, 0};
  constexpr int kN = 4000;
  for (int i = 0; i < kN; ++i) {
    LightSample s;
    float weight = 0;
    ASSERT_TRUE(pick_light_by_contribution(lights, x, n, (i + 0.5f) / kN, s, weight));
    const int which = s.distance > 1.5f ? 0 : s.direction.y > 0 ? 1 : 2;
    ++chosen[which];
    EXPECT_NEAR(weight, which == 0 ? 4.0f : 4.0f / 3.0f, 1e-4f);  // 1 / probability
  }
  EXPECT_NEAR(chosen[0], kN / 4, 1);
  EXPECT_NEAR(chosen[1], 3 * kN / 4, 1);
  EXPECT_EQ(chosen[2], 0);
  LightSample s;
  float weight = 0;
  ASSERT_TRUE(pick_light_by_contribution(lights, x, -n, 0.5f, s, weight));  // facing down: only the one below
  EXPECT_LT(s.direction.y, 0);
  EXPECT_EQ(weight, 1.0f);
  EXPECT_FALSE(pick_light_by_contribution(lights, vec3(0, 3, 0), n, 0.5f, s, weight));  // every light below
}

TEST(LightPick, AgreesWithThePickByPowerOnANightStreetWithLessNoise) {
  // A dark ground with bright patches under eight narrow spot lights spread over 48 m and four
  // dim point lights: picked by power, a patch's own spot light is chosen at one vertex in nine.
  Scene scene;
  Material ground, patch;
  ground.albedo = vec3(0.1f);
  patch.albedo = vec3(0.8f);
  add_ground(scene, 40, 0, ground);
  Job job = make_job(Product::kIrradiance, 32.0, 64, {1}, 0, 4096);
  testing::add_spot_lit_patches(scene, job.lighting, 8, -24.0f, 6.5f, 4.0f, patch);
  for (int i = 0; i < 4; ++i) job.lighting.point_lights.push_back({vec3(-20.0f + 13 * i, 4, 0), vec3(20)});
  scene.commit();
  std::vector<vec3> points;
  for (float x : {-20.0f, -7.0f, 0.0f, 9.0f, 20.0f})
    for (float z : {-2.0f, 2.0f}) points.push_back({x, 1.5f, z});
  auto run = [&](bool by_contribution, int samples) {
    Job j = job;
    j.samples = samples;
    j.settings.lights_by_contribution = by_contribution;
    return estimate_points(scene, j, points, samples);
  };
  const std::vector<PointEstimate> picked = run(true, 4096), power = run(false, 4096), power16 = run(false, 65536);
  const testing::Agreement a = testing::agreement(picked, power16, power);
  a.print("by contribution (reference: by power at 16x)");
  EXPECT_LT(std::abs(a.z), 4.0);
  EXPECT_LT(a.se, 0.6 * a.baseline_se);
}

// Signs: emissive boxes along a 72 m street.
Scene& sign_street(Scene& scene) {
  Material ground, sign;
  ground.albedo = vec3(0.3f);
  add_ground(scene, 60, 0, ground);
  for (int i = 0; i < 9; ++i) {
    sign.emission = vec3(10.0f + 4 * i, 8, 20.0f - 2 * i);
    sign.albedo = vec3(0.2f);
    const float x = -36.0f + 9 * i, z = (i % 2 ? 3.0f : -3.0f);
    add_box(scene, vec3(x - 1, 3, z - 0.2f), vec3(x + 1, 4, z + 0.2f), sign);
  }
  scene.commit();
  return scene;
}

TEST(LightPick, EmittersNearAReceiverHaveTheDensityTheySampleWith) {
  Scene scene;
  const EmissiveTriangles emitters(sign_street(scene));
  EXPECT_EQ(emitters.size(), 9u * 12);
  EXPECT_GE(emitters.clusters(), 9u);
  const vec3 receiver(-30, 1, 0);
  int near = 0, seen = 0;
  constexpr int kN = 2000;
  for (int i = 0; i < kN; ++i) {
    const Sample2 pick{(i + 0.5f) / kN, 0.5f}, point{0.3f, 0.6f};
    const EmitterDirection e = emitters.sample_near(receiver, pick, point);
    if (!(e.pdf > 0)) continue;  // behind the emitting face
    // The density it reports is the one pdf_area_near gives the triangle it landed on.
    const SurfaceHit hit = scene.intersect(receiver, e.direction);
    if (!hit.hit || hit.t < e.distance * 0.999f) continue;
    const float cos_e = -glm::dot(e.direction, hit.normal);
    EXPECT_NEAR(e.pdf, EmissiveTriangles::to_solid_angle(emitters.pdf_area_near(hit.primitive, receiver), hit.t, cos_e),
                1e-3f * e.pdf);
    near += std::abs(hit.position.x - receiver.x) < 8;
    ++seen;
  }
  // By power the two signs within 8 m hold 12 % of the power.
  EXPECT_GT(seen, kN / 4);
  EXPECT_GT(near, seen / 2);
}

TEST(LightPick, EmittersByContributionAgreeWithThePickByPowerWithLessNoise) {
  Scene scene;
  sign_street(scene);
  Job job = make_job(Product::kIrradiance, 40.0, 64, {1}, 0, 4096);
  std::vector<vec3> points;
  for (float x : {-33.0f, -20.0f, -4.0f, 9.0f, 27.0f})
    for (float z : {-1.5f, 1.5f}) points.push_back({x, 1.5f, z});
  auto run = [&](bool near, int samples) {
    Job j = job;
    j.samples = samples;
    j.settings.emitters_by_contribution = near;
    return estimate_points(scene, j, points, samples);
  };
  const std::vector<PointEstimate> picked = run(true, 4096), power = run(false, 4096), power64 = run(false, 262144);
  const testing::Agreement a = testing::agreement(picked, power64, power);
  a.print("emitters by contribution (reference: by power at 64x)");
  EXPECT_LT(std::abs(a.z), 4.0);
  EXPECT_LT(a.rms_z, 1.6);
  EXPECT_LT(a.se, 0.6 * a.baseline_se);
}

}  // namespace bakefarm
