// Validity on open geometry (validity.h): shells made for it, the sample rules side by side, and
// a dark-bleed test.
#include "bake/bake.h"
#include "bake/test_scenes.h"

#include <gtest/gtest.h>

#include <cstdio>

namespace bakefarm {

using testing::add_box;
using testing::add_ground;
using testing::add_horizontal;
using testing::add_quad;
using testing::make_job;

namespace {

Material grey() {
  Material m;
  m.albedo = vec3(0.5f);
  return m;
}

// A 6 m box (outward faces) standing on the ground, without its floor (and without its roof).
void add_open_box(Scene& scene, bool roof) {
  const Material m = grey();
  add_quad(scene, {-3, 0, -3}, {-3, 6, -3}, {3, 6, -3}, {3, 0, -3}, m);  // -z wall, facing -z
  add_quad(scene, {3, 0, 3}, {3, 6, 3}, {-3, 6, 3}, {-3, 0, 3}, m);      // +z
  add_quad(scene, {-3, 0, 3}, {-3, 6, 3}, {-3, 6, -3}, {-3, 0, -3}, m);  // -x
  add_quad(scene, {3, 0, -3}, {3, 6, -3}, {3, 6, 3}, {3, 0, 3}, m);      // +x
  if (roof) add_horizontal(scene, -3, 3, -3, 3, 6, true, m);
}

// 16 x 16 texels of 1 m on a slice at 1 m around the origin, constant sky.
Job slice_job(ValidityRule rule, int samples = 256) {
  Job job = make_job(Product::kIrradiance, 8.0, 16, {1}, 0, samples);
  job.lighting.sky.radiance = vec3(1);
  job.settings.validity = rule;
  return job;
}

// Texel (ix, iz) covers [ix - 8, ix - 7] x [iz - 8, iz - 7].
bool inside_box(int ix, int iz) {
  return ix >= 5 && ix < 11 && iz >= 5 && iz < 11;
}

}  // namespace

TEST(OpenShells, ABoxMissingItsFloorIsInsideUnderTheTwoSidedRules) {
  for (bool roof : {true, false}) {
    Scene scene;
    add_ground(scene, 100, 0, grey());
    add_open_box(scene, roof);
    scene.commit();
    for (ValidityRule rule : {ValidityRule::kPaired, ValidityRule::kTwoSided}) {
      TileResult t = bake_tile(scene, slice_job(rule));
      for (int iz = 0; iz < 16; ++iz)
        for (int ix = 0; ix < 16; ++ix) {
          const float v = t.valid[iz * 16 + ix];
          // With a roof the inside is closed: every sample is dropped. Without one the box is a
          // tube standing on the ground, reachable from the sky: only the near-vertical lines
          // (sky above, ground below) are kept, too few for the texel to count as valid.
          if (inside_box(ix, iz)) {
            if (roof) EXPECT_EQ(v, 0.0f) << "texel " << ix << "," << iz;
            else EXPECT_LT(v, 0.25f) << "texel " << ix << "," << iz;
          } else {
            // Outside: free (a grazing ray may slip through the seam of two quads at a corner).
            EXPECT_GE(v, 0.98f) << "roof " << roof << " texel " << ix << "," << iz;
          }
        }
    }
    if (!roof) {
      // The tube's inside texels keep 4-20 % of their samples (valid: above min_valid_fraction);
      // the texel rule declares them inside: most of their directions meet a back face first.
      Job texel_rule = slice_job(ValidityRule::kPaired);
      texel_rule.settings.max_backface_fraction = 0.5;
      TileResult t = bake_tile(scene, texel_rule);
      for (int iz = 0; iz < 16; ++iz)
        for (int ix = 0; ix < 16; ++ix)
          if (inside_box(ix, iz)) EXPECT_EQ(t.valid[iz * 16 + ix], 0.0f) << "texel " << ix << "," << iz;
    }
    // The reference renderer's rule keeps the samples that look down onto the ground inside.
    TileResult w = bake_tile(scene, slice_job(ValidityRule::kWOnly));
    EXPECT_GT(w.valid[8 * 16 + 8], 0.3f);
    // ... unless the texel rule declares the texel inside (Unreal's 30 %).
    Job texel_rule = slice_job(ValidityRule::kWOnly);
    texel_rule.settings.max_backface_fraction = 0.3;
    TileResult wt = bake_tile(scene, texel_rule);
    EXPECT_EQ(wt.valid[8 * 16 + 8], 0.0f);
    EXPECT_EQ(wt.valid[0], 1.0f);
  }
}

TEST(OpenShells, ALoneFacadePlaneHidesOnlyWhatIsBehindIt) {
  // One quad at z = 0, facing +z (the street side), 12 m wide and 10 m tall.
  Scene scene;
  add_quad(scene, {6, 0, 0}, {6, 10, 0}, {-6, 10, 0}, {-6, 0, 0}, grey());
  scene.commit();
  for (ValidityRule rule : {ValidityRule::kPaired, ValidityRule::kTwoSided, ValidityRule::kWOnly}) {
    TileResult t = bake_tile(scene, slice_job(rule));
    for (int iz = 0; iz < 16; ++iz)
      for (int ix = 0; ix < 16; ++ix) {
        const float v = t.valid[iz * 16 + ix];
        if (iz >= 8) EXPECT_EQ(v, 1.0f);  // in front: never sees its back
        else EXPECT_LT(v, 1.0f);          // behind: the directions through the plane are dropped
        // The lines through the plane are about the same share either way, so nothing behind
        // it is inside: the texels stay valid (under w_only only the half that looks at it).
        if (iz < 8 && rule == ValidityRule::kWOnly) EXPECT_GE(v, 0.5f);
      }
  }
}

TEST(OpenShells, NoValidTexelReadsDarkerThanItsReachableNeighbourhood) {
  // Dark bleed: texels along the walls of the floorless box are partly inside it. Their inside
  // samples (looking down onto the dark ground under the box) must not darken them: each valid
  // texel that is partly inside reads at least 75 % of its brightest fully free neighbour (the
  // wall itself darkens a texel beside it to ~84 % here; a texel half inside with its inside
  // samples kept reads ~60 %). The w_only rule keeps those samples, and fails the same check.
  Scene scene;
  add_ground(scene, 100, 0, grey());
  add_open_box(scene, true);
  scene.commit();
  for (ValidityRule rule : {ValidityRule::kPaired, ValidityRule::kWOnly}) {
    float worst = 1;
    int checked = 0;
    for (double shift : {0.0, 0.5}) {  // texel edges on the walls, or the walls through the texels
      Job job = slice_job(rule, 512);
      job.zone.x0 += shift;
      job.zone.x1 += shift;
      job.zone.z0 += shift;
      job.zone.z1 += shift;
      TileResult t = bake_tile(scene, job);
      auto value = [&](int ix, int iz) { return t.value[(iz * 16 + ix) * 3 + 1]; };
      for (int iz = 1; iz < 15; ++iz)
        for (int ix = 1; ix < 15; ++ix) {
          const float v = t.valid[iz * 16 + ix];
          if (!(v >= 0.05f) || v == 1.0f) continue;  // invalid, or no part inside
          float best = 0;
          for (int dz = -1; dz <= 1; ++dz)
            for (int dx = -1; dx <= 1; ++dx)
              if (t.valid[(iz + dz) * 16 + ix + dx] == 1.0f) best = std::max(best, value(ix + dx, iz + dz));
          if (!(best > 0)) continue;
          worst = std::min(worst, value(ix, iz) / best);
          ++checked;
        }
    }
    std::printf("dark bleed, %s rule: darkest partly inside texel / brightest free neighbour %.3f (%d texels)\n",
                rule == ValidityRule::kPaired ? "paired" : "w_only", worst, checked);
    if (rule == ValidityRule::kPaired) {
      EXPECT_GT(checked, 10);
      EXPECT_GE(worst, 0.75f);
    } else {
      EXPECT_LT(worst, 0.75f);
    }
  }
}

}  // namespace bakefarm
