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

// Points at 1.5 m (x by z) with 4,096 samples and the pick `by_contribution` on, against the pick
// by power at `reference_samples`; the baseline the pick by power at 4,096.
testing::Agreement picked_against_power(const Scene& scene, const Job& job, bool BakeSettings::*by_contribution,
                                        std::initializer_list<float> xs, std::initializer_list<float> zs,
                                        int reference_samples) {
  std::vector<vec3> points;
  for (float x : xs)
    for (float z : zs) points.push_back({x, 1.5f, z});
  auto run = [&](bool on, int samples) {
    Job j = job;
    j.samples = samples;
    j.settings.*by_contribution = on;
    return estimate_points(scene, j, points, samples);
  };
  return testing::agreement(run(true, 4096), run(false, reference_samples), run(false, 4096));
}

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
  const testing::Agreement a =
      picked_against_power(scene, job, &BakeSettings::lights_by_contribution, {-20, -7, 0, 9, 20}, {-2, 2}, 65536);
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
  const testing::Agreement a = picked_against_power(scene, job, &BakeSettings::emitters_by_contribution,
                                                    {-33, -20, -4, 9, 27}, {-1.5f, 1.5f}, 262144);
  a.print("emitters by contribution (reference: by power at 64x)");
  EXPECT_LT(std::abs(a.z), 4.0);
  EXPECT_LT(a.rms_z, 1.6);
  EXPECT_LT(a.se, 0.6 * a.baseline_se);
}

}  // namespace bakefarm
