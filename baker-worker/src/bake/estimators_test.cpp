// The extended estimators: adaptive sampling, the radiance cache, centre samples, the random
// sampler; closed forms, and determinism across tiling and threads.
#include "bake/adaptive.h"
#include "bake/bake.h"
#include "bake/estimators.h"
#include "bake/radiance_cache.h"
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

// The street with its buildings 1 m into the ground; 64 samples.
void build_street(Scene& scene) {
  testing::add_street(scene, -1);
}
Job street_job() {
  return testing::street_job(Product::kIrradiance, 64);
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

}  // namespace

// `n` samples spread round-robin over the batches, value(i) each (valid when not negative).
template <class F>
TexelStats stats_of(int batches, int n, F value) {
  TexelStats s(batches);
  for (int i = 0; i < n; ++i) {
    s.taken = i + 1;
    double v = value(i);
    if (v >= 0) s.add(i % batches, vec3(static_cast<float>(v)), v);
  }
  return s;
}

TEST(Adaptive, ChecksOnlyAtPowersOfTwoTimesTheMinimum) {
  AdaptiveRule rule(256, 0.05, 16);
  EXPECT_TRUE(rule.is_check(16));
  EXPECT_TRUE(rule.is_check(32));
  EXPECT_TRUE(rule.is_check(128));
  EXPECT_FALSE(rule.is_check(17));
  EXPECT_FALSE(rule.is_check(48));
  EXPECT_FALSE(rule.is_check(256));  // the end, not a check
  EXPECT_TRUE(rule.stop(stats_of(1, 256, [](int) { return -1; })));
  // Constant samples: zero error, stops at the first check.
  EXPECT_TRUE(rule.stop(stats_of(1, 16, [](int) { return 1; })));
  EXPECT_FALSE(rule.stop(stats_of(1, 15, [](int) { return 1; })));
  // Noisy samples (mean 1, sd 1): standard error 1/sqrt(n) > 0.05 until n >= 400.
  EXPECT_FALSE(rule.stop(stats_of(1, 128, [](int i) { return i % 2 ? 2.0 : 0.0; })));
  AdaptiveRule off(256, 0, 0);
  EXPECT_FALSE(off.stop(stats_of(1, 16, [](int) { return 1; })));
  // Without a target a texel is never converged, but one inside solids still stops: 0 valid of
  // 64 is confidently below a 5 % valid fraction (0 of 32 is not: that needs 3 / 0.05 = 60).
  AdaptiveRule fixed(2048, 0, 32, 1, 0.05);
  EXPECT_FALSE(fixed.stop(stats_of(1, 32, [](int) { return -1; })));
  EXPECT_TRUE(fixed.stop(stats_of(1, 64, [](int) { return -1; })));
  EXPECT_FALSE(fixed.stop(stats_of(1, 128, [](int) { return 1; })));
  EXPECT_FALSE(fixed.stop(stats_of(1, 512, [](int i) { return i % 8 ? -1 : 1; })));  // 12.5 % valid
  // The minimum is whole rounds of the batches (8 batches of antithetic pairs: 16 samples).
  EXPECT_EQ(AdaptiveRule(256, 0.05, 40, 16).min_samples(), 48);
}

TEST(Adaptive, CheckStepsAddConvergenceChecksBetweenTheDoublings) {
  // 8 batches of pairs (16 samples a round), first check 256, two steps: 256, 384, 512, 768 ...
  AdaptiveRule rule(2048, 0.05, 256, 16, 0.05, 1, 0, /*check_steps=*/2);
  for (int n : {256, 384, 512, 768, 1024, 1536}) EXPECT_TRUE(rule.is_convergence_check(n)) << n;
  for (int n : {128, 272, 320, 640, 1280, 2048}) EXPECT_FALSE(rule.is_convergence_check(n)) << n;
  EXPECT_FALSE(rule.is_check(384));  // the inside and invalid rules stay at the doublings
  // Four steps, rounded up to whole rounds: 256 + 64 i, then 512 + 128 i.
  AdaptiveRule four(2048, 0.05, 256, 16, 0.05, 1, 0, 4);
  for (int n : {320, 384, 448, 640, 896}) EXPECT_TRUE(four.is_convergence_check(n)) << n;
  EXPECT_FALSE(four.is_convergence_check(576));
  // One step: the doublings only, as before.
  AdaptiveRule one(2048, 0.05, 256, 16);
  EXPECT_FALSE(one.is_convergence_check(384));
  // Constant samples converge at an in-between check; all-invalid ones are judged only at doublings.
  EXPECT_TRUE(rule.stop(stats_of(8, 384, [](int) { return 1.0; })));
  EXPECT_FALSE(rule.stop(stats_of(8, 384, [](int) { return -1.0; })));
  EXPECT_TRUE(rule.stop(stats_of(8, 512, [](int) { return -1.0; })));
  // The inside and invalid rules keep their own first check: with the first convergence check at
  // 512, a texel with no valid sample still stops at 64 (0 of 64 is below a 5 % valid fraction),
  // while constant values wait for 512.
  AdaptiveRule late(2048, 0.01, 512, 16, 0.05, 1, 0, 2);
  EXPECT_TRUE(late.stop(stats_of(8, 64, [](int) { return -1.0; })));
  EXPECT_FALSE(late.stop(stats_of(8, 64, [](int) { return 1.0; })));
  EXPECT_FALSE(late.stop(stats_of(8, 256, [](int) { return 1.0; })));
  EXPECT_TRUE(late.stop(stats_of(8, 512, [](int) { return 1.0; })));
  // Without a target there is nothing to converge: no in-between checks.
  EXPECT_FALSE(AdaptiveRule(2048, 0, 256, 16, 0.05, 1, 0, 2).is_convergence_check(384));
}

TEST(Adaptive, TheBatchErrorIsTheSpreadOfTheBatchMeans) {
  // Batch b's samples are all b: the batch means 0..7 have standard deviation sqrt(6), so the
  // standard error of their mean is sqrt(6 / 8); the pooled sqrt(var / n) would be far smaller.
  TexelStats s = stats_of(8, 64, [](int i) { return i % 8; });
  EXPECT_NEAR(s.standard_error(0), std::sqrt(6.0 / 8.0), 1e-12);
  EXPECT_NEAR(s.lum_standard_error(), std::sqrt(6.0 / 8.0), 1e-12);
  // Identical batches: no error, however noisy each sample is.
  TexelStats same = stats_of(8, 64, [](int i) { return (i / 8) % 2 ? 3.0 : 1.0; });
  EXPECT_NEAR(same.standard_error(0), 0.0, 1e-12);
  // Invalid samples: the ratio estimator. Batches with equal means but unequal valid counts have
  // no error; the texel mean is the valid samples' mean.
  TexelStats ratio = stats_of(4, 64, [](int i) { return (i / 4) % ((i % 4) + 1) ? -1.0 : 2.0; });
  EXPECT_NEAR(ratio.mean(0), 2.0, 1e-12);
  EXPECT_NEAR(ratio.standard_error(0), 0.0, 1e-12);
}

TEST(Adaptive, NeverStopsOnAnAllZeroStartOrOnTooFewValidSamples) {
  AdaptiveRule rule(256, 0.05, 64, 16, 0.04);
  // 64 valid zeros: no light found yet is not converged.
  EXPECT_FALSE(rule.stop(stats_of(8, 64, [](int) { return 0.0; })));
  EXPECT_TRUE(rule.stop(stats_of(8, 64, [](int) { return 1.0; })));
  // Light in one batch only: its spread says "not converged".
  EXPECT_FALSE(rule.stop(stats_of(8, 64, [](int i) { return i == 3 ? 1.0 : 0.0; })));
  // A small free fraction (1 valid sample in 8, constant value): 8 valid of 64 are too few to
  // judge, 32 of 256 would be enough (but 256 is the end anyway); it is not declared invalid,
  // since 1/8 is above min_valid_fraction.
  auto eighth = [](int i) { return i % 8 == 0 && i % 16 != 0 ? 1.0 : i % 16 == 0 ? 1.0 : -1.0; };
  EXPECT_FALSE(rule.stop(stats_of(8, 64, eighth)));
  EXPECT_FALSE(rule.stop(stats_of(8, 128, eighth)));
  // No valid sample in 64: could still be 4 % free; in 128 it is declared invalid (3/128 < 0.04).
  EXPECT_FALSE(rule.stop(stats_of(8, 64, [](int) { return -1.0; })));
  EXPECT_TRUE(rule.stop(stats_of(8, 128, [](int) { return -1.0; })));
  // Without a min_valid_fraction such a texel samples to the end.
  EXPECT_FALSE(AdaptiveRule(256, 0.05, 64, 16, 0).stop(stats_of(8, 128, [](int) { return -1.0; })));
}

TEST(Adaptive, ABoundedEstimatorsErrorIsAtLeastOneSampleWorth) {
  // Every batch 2 of its 8 samples unoccluded (AO 0.25): the batches agree, so the spread says 0.
  auto quarter = [](int i) { return (i / 8) % 4 == 0 ? 1.0 : 0.0; };
  EXPECT_NEAR(stats_of(8, 64, quarter).lum_standard_error(), 0.0, 1e-12);
  AdaptiveRule unbounded(2048, 0.01, 64, 16);  // irradiance: no floor, as before
  EXPECT_TRUE(unbounded.stop(stats_of(8, 64, quarter)));
  AdaptiveRule ao(2048, 0.01, 64, 16, 0.05, 1, /*sample_range=*/1);
  // The floor, 1 / 64, is 6 % of 0.25: not converged until 1 / n <= 1 % of 0.25, n >= 400.
  EXPECT_FALSE(ao.stop(stats_of(8, 64, quarter)));
  EXPECT_FALSE(ao.stop(stats_of(8, 256, quarter)));
  EXPECT_TRUE(ao.stop(stats_of(8, 512, quarter)));
  // Unoccluded everywhere: 1 / 64 > 1 %, 1 / 128 < 1 % (at least 1 / target samples agree).
  EXPECT_FALSE(ao.stop(stats_of(8, 64, [](int) { return 1.0; })));
  EXPECT_TRUE(ao.stop(stats_of(8, 128, [](int) { return 1.0; })));
  // Half the samples invalid: the floor counts valid ones (64 of 128 -> 1 / 64).
  EXPECT_FALSE(ao.stop(stats_of(8, 128, [](int i) { return (i / 8) % 2 ? -1.0 : 1.0; })));
  EXPECT_TRUE(ao.stop(stats_of(8, 256, [](int i) { return (i / 8) % 2 ? -1.0 : 1.0; })));
}

TEST(Adaptive, AoTexelsStopOnlyWithOneSampleWorthBelowTheTarget) {
  // The street's AO with a 2 % target from 64 samples: a texel stopped before its last sample
  // has at least 1 / 0.02 = 50 unoccluded valid samples (mean x n), and some texels do stop early.
  Scene scene;
  build_street(scene);
  scene.commit();
  Job job = testing::street_job(Product::kAo, 1024);
  job.settings.ao_radius = 10;
  job.settings.target_rel_error = 0.02;
  job.settings.min_samples = 64;
  int early = 0;
  for (int level = 0; level < 3; ++level) {
    job.level = level;
    job.tile = {0, 0, 32 >> level, 32 >> level};
    TileResult r = bake_tile(scene, job);
    for (size_t t = 0; t < r.count.size(); ++t) {
      if (r.valid[t] <= 0) continue;
      const double taken = r.count[t] / r.valid[t];
      if (taken > 1023) continue;
      ++early;
      EXPECT_GE(r.value[t] * r.count[t], 50.0 * (1 - 1e-3)) << level << " " << t;
    }
  }
  EXPECT_GT(early, 0);
}

TEST(Adaptive, TheTexelRuleDeclaresInsideOnlyAboveItsThreshold) {
  AdaptiveRule rule(256, 0.05, 64, 16, 0.05, 0.3);
  auto with_backfaces = [](int n, int backface) {
    TexelStats s = stats_of(8, n, [](int i) { return i % 8; });  // batches far apart: never converged
    s.backface = backface;
    return s;
  };
  EXPECT_TRUE(rule.inside(with_backfaces(256, 78)));
  EXPECT_FALSE(rule.inside(with_backfaces(256, 76)));
  // Early: only when the share is above 30 % by three binomial standard deviations.
  EXPECT_FALSE(rule.stop(with_backfaces(64, 25)));
  EXPECT_TRUE(rule.stop(with_backfaces(64, 40)));
  EXPECT_FALSE(AdaptiveRule(256, 0.05, 64, 16, 0.05, 1).inside(with_backfaces(256, 256)));
}

TEST(Estimators, DeterministicAcrossTilesAndThreads) {
  Scene scene;
  build_street(scene);
  scene.commit();
  for (int variant = 0; variant < 3; ++variant) {
    Job job = street_job();
    if (variant == 0) job.settings.target_rel_error = 0.05;
    if (variant == 1) job.settings.estimator = "cache";
    if (variant == 2) {
      job.settings.estimator = "cache";
      job.settings.target_rel_error = 0.05;
      job.settings.sampler = SamplerKind::kRandom;
    }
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
    EXPECT_TRUE(same_bits(one.value, four.value)) << variant;
    EXPECT_TRUE(same_bits(one.value, threads1.value)) << variant;
    EXPECT_TRUE(same_bits(one.variance, threads1.variance)) << variant;
    EXPECT_TRUE(same_bits(one.count, four.count)) << variant;
  }
}

TEST(Estimators, CacheMatchesTheFurnace) {
  // Closed room of albedo rho emitting Le: the cached radiance is Le / (1 - rho) everywhere.
  const float rho = 0.8f, le = 1.0f;
  Scene scene;
  Material wall;
  wall.albedo = vec3(rho);
  wall.emission = vec3(le);
  add_box(scene, vec3(-5), vec3(5), wall, /*inward=*/true);
  scene.commit();
  Job job = make_job(Product::kIrradiance, 4.0, 16, {-3, 0, 3}, 1, 64);
  job.settings.estimator = "cache";
  job.settings.cache_samples = 256;
  const double expected = M_PI * le / (1.0 - rho);
  TileResult t = bake_tile(scene, job);
  EXPECT_NEAR(tile_mean(t, 0).mean, expected, 0.01 * expected);
}

TEST(Estimators, CacheAndAdaptiveMatchThePathTracerOnAStreet) {
  Scene scene;
  build_street(scene);
  scene.commit();
  Job job = street_job();
  job.samples = 256;
  TileResult path = bake_tile(scene, job);
  Job cached = job;
  cached.settings.estimator = "cache";
  cached.settings.cache_cell = 0.25;
  cached.settings.cache_samples = 128;
  TileResult cache = bake_tile(scene, cached);
  Job adaptive = job;
  adaptive.settings.target_rel_error = 0.1;
  TileResult ad = bake_tile(scene, adaptive);
  Job centre = job;
  centre.settings.area_average = false;
  TileResult c = bake_tile(scene, centre);
  const double ref = tile_mean(path, 1).mean;
  EXPECT_NEAR(tile_mean(cache, 1).mean, ref, 0.03 * ref);
  EXPECT_NEAR(tile_mean(ad, 1).mean, ref, 0.02 * ref);
  EXPECT_NEAR(tile_mean(c, 1).mean, ref, 0.03 * ref);
  double samples_adaptive = 0, samples_path = 0;
  for (size_t i = 0; i < path.count.size(); ++i) {
    samples_adaptive += ad.count[i];
    samples_path += path.count[i];
  }
  EXPECT_LT(samples_adaptive, 0.9 * samples_path);  // it does stop early somewhere
}

TEST(Estimators, PointsAgreeWithTexelCentresAndDoNotDependOnThreads) {
  Scene scene;
  build_street(scene);
  scene.commit();
  Job job = street_job();
  std::vector<vec3> points = {{0, 1, 0}, {-1, 2, 5}, {12, 1, -12}, {-5, 5, 0} /* inside */};
  std::vector<PointEstimate> a, b;
  {
    ThreadSetup t(1);
    a = estimate_points(scene, job, points, 512);
  }
  {
    ThreadSetup t(2);
    b = estimate_points(scene, job, points, 512);
  }
  for (size_t i = 0; i < points.size(); ++i) {
    EXPECT_EQ(a[i].mean.y, b[i].mean.y);
    EXPECT_EQ(a[i].valid, b[i].valid);
  }
  EXPECT_EQ(a[3].valid, 0);
  EXPECT_EQ(a[0].valid, 512);
  EXPECT_GT(a[0].mean.y, 0);
}

TEST(RadianceCache, CellKeysStayInsideTheTriangle) {
  for (int k : {1, 2, 7, 4096})
    for (float u : {0.0f, 0.3f, 0.999f, 1.0f})
      for (float v : {0.0f, 0.5f, 1.0f}) {
        if (u + v > 1.0001f) continue;
        uint64_t key = RadianceCache::cell_key(5, 3, k, u, v);
        EXPECT_EQ(key >> 30, 5u);
        EXPECT_EQ((key >> 26) & 15, 3u);
        uint64_t index = key & ((1ull << 26) - 1);
        int i = static_cast<int>((index >> 1) / k), j = static_cast<int>((index >> 1) % k);
        EXPECT_LE(i + j, k - 1);
        if (index & 1) {
          EXPECT_LE(i + j, k - 2);
        }
      }
}

TEST(Adaptive, NoTexelEndsBlackWhereAnotherSeedFindsLight) {
  // A closed room (10 x 10 x 4 m, walls facing in, albedo 0.8) lit only by a constant sky
  // through a 1.5 m square hole in its roof: a path finds the sky in a few per cent of samples,
  // so the first check (64 samples) often sees none. The old rule stopped there ("all zero:
  // converged") and left such texels black; no light found yet must not count as converged.
  Scene scene;
  Material wall;
  wall.albedo = vec3(0.8f);
  add_box(scene, vec3(-5, 0, -5), vec3(5, 4, 5), wall, /*inward=*/true);
  scene.commit();
  Scene holed;
  {
    // The same room, its roof made of four quads around the hole (facing down, into the room).
    const float h = 4, r = 0.75f;
    add_horizontal(holed, -5, 5, -5, 5, 0, true, wall);
    add_horizontal(holed, -5, -r, -5, 5, h, false, wall);
    add_horizontal(holed, r, 5, -5, 5, h, false, wall);
    add_horizontal(holed, -r, r, -5, -r, h, false, wall);
    add_horizontal(holed, -r, r, r, 5, h, false, wall);
    testing::add_quad(holed, {-5, 0, -5}, {5, 0, -5}, {5, h, -5}, {-5, h, -5}, wall);  // -z wall, facing +z
    testing::add_quad(holed, {5, 0, 5}, {-5, 0, 5}, {-5, h, 5}, {5, h, 5}, wall);      // +z wall, facing -z
    testing::add_quad(holed, {-5, 0, 5}, {-5, 0, -5}, {-5, h, -5}, {-5, h, 5}, wall);  // -x wall, facing +x
    testing::add_quad(holed, {5, 0, -5}, {5, 0, 5}, {5, h, 5}, {5, h, -5}, wall);      // +x wall, facing -x
    holed.commit();
  }
  Job job = make_job(Product::kIrradiance, 4.5, 16, {1}, 0, 512);
  job.lighting.sky.radiance = vec3(1);
  job.settings.target_rel_error = 0.05;
  job.settings.min_samples = 64;
  TileResult closed = bake_tile(scene, job);
  for (size_t i = 0; i < closed.value.size(); ++i) EXPECT_EQ(closed.value[i], 0.0f);  // no light anywhere
  for (float v : closed.valid) EXPECT_EQ(v, 1.0f);
  std::vector<TileResult> seeds;
  for (uint64_t seed : {1, 2, 3}) {
    job.seed = seed;
    seeds.push_back(bake_tile(holed, job));
  }
  int black_where_lit = 0, lit = 0;
  double samples = 0;
  for (size_t t = 0; t < seeds[0].valid.size(); ++t) {
    bool any = false, some_black = false;
    for (const TileResult& r : seeds) {
      ASSERT_GT(r.valid[t], 0.9f);
      const bool black = r.value[t * 3 + 1] == 0.0f;
      any = any || !black;
      some_black = some_black || black;
      samples += r.count[t];
    }
    lit += any;
    black_where_lit += any && some_black;
  }
  EXPECT_EQ(lit, static_cast<int>(seeds[0].valid.size()));
  EXPECT_EQ(black_where_lit, 0);
  // Rare light is noisy: these texels do not reach 5 % and take every sample.
  EXPECT_GT(samples / (3.0 * seeds[0].valid.size()), 256.0);
}

TEST(Adaptive, EarlyStopsDoNotReadLowWhereLightIsRare) {
  // A ground plane (albedo 0.5) under a constant sky, and 3 m above it a 1.5 m square lamp facing
  // down that only chance hits find (no emitter sampling): from the texels below it fills 0.1-2 %
  // of the directions and adds 0.2-8 % to A. The rest of the light is two constant radiances, so
  // a texel whose first samples miss the lamp has batches that agree exactly: its stated error is
  // 0 although it reads low. Stopping there is a bias, not noise: with the first check at 64 the
  // tile reads 0.77 % low. From 512 (the final's first check) the lamp is seen before a texel may
  // stop wherever it fills more than a few 1/512 of the directions; the far texels, where it fills
  // less, still miss it at times: 0.13 % low (0.28 % from 256). No rule on a texel's own samples
  // can see light it has not found (docs/results.md, "Adaptive stopping reads low where light is rare").
  Scene scene;
  Material ground, lamp;
  ground.albedo = vec3(0.5f);
  lamp.albedo = vec3(0);
  lamp.emission = vec3(4);
  add_horizontal(scene, -200, 200, -200, 200, 0, true, ground);
  add_horizontal(scene, -0.75f, 0.75f, -0.75f, 0.75f, 4, false, lamp);
  scene.commit();
  Job job = make_job(Product::kIrradiance, 8.0, 16, {1}, 0, 2048);
  job.lighting.sky.radiance = vec3(1);
  job.settings.sample_emitters = false;
  const auto sum = [](const TileResult& r) {
    double total = 0, variance = 0;
    for (size_t t = 0; t < r.valid.size(); ++t) {
      total += r.value[t * 3 + 1];
      variance += double(r.error[t * 3 + 1]) * r.error[t * 3 + 1];
    }
    return std::pair(total, std::sqrt(variance));
  };
  job.seed = 7;
  const auto [expected, expected_se] = sum(bake_tile(scene, job));  // 2,048 samples every texel
  job.seed = 1;
  job.settings.target_rel_error = 0.01;
  job.settings.min_samples = 64;
  const auto [early, early_se] = sum(bake_tile(scene, job));
  job.settings.min_samples = 512;  // the final's rule
  job.settings.check_steps = 2;
  const TileResult late_tile = bake_tile(scene, job);
  const auto [late, late_se] = sum(late_tile);
  const double early_bias = early / expected - 1, late_bias = late / expected - 1;
  const double late_z = (late - expected) / std::hypot(late_se, expected_se);
  RecordProperty("early_bias_percent", std::to_string(100 * early_bias));
  RecordProperty("late_bias_percent", std::to_string(100 * late_bias));
  EXPECT_LT(early_bias, -0.005) << "the scene no longer shows the early-stop bias";
  EXPECT_LT(std::abs(late_bias), 0.0025) << "bias " << 100 * late_bias << " %, z " << late_z;
  EXPECT_LT(std::abs(late_bias), 0.25 * std::abs(early_bias)) << 100 * late_bias << " against " << 100 * early_bias;
  double samples = 0;
  for (float c : late_tile.count) samples += c;
  EXPECT_LT(samples / late_tile.count.size(), 2048.0);  // and it is still adaptive
}

TEST(Estimators, EmitterSamplingAtThePointAgreesWithChanceHitsInAnOpenShell) {
  // A 6 m room without roof or floor (outward walls) on the ground, a lamp facing down 3 m above
  // its open top, a dim sky. Inside, the validity rule drops the directions that meet a wall's
  // inside, so a texel's mean is over the kept directions; the point's emitter sample must count
  // the lamp only along kept directions and for every sample, kept or not (integrators.h,
  // light_at_point); counted along every visible direction and for kept samples only, it read
  // -58 % here. Compared over the points' sum: chance hits of the lamp are rare, so their
  // per-point standard errors understate their error (they read 0.7-4 % low at 16384 samples).
  constexpr int kSamples = 16384;
  Scene scene;
  Material ground, wall, lamp;
  ground.albedo = vec3(0.3f);
  wall.albedo = vec3(0.6f);
  lamp.emission = vec3(60);
  add_ground(scene, 30, 0, ground);
  add_quad(scene, {-3, 0, -3}, {-3, 6, -3}, {3, 6, -3}, {3, 0, -3}, wall);  // -z wall, facing -z
  add_quad(scene, {3, 0, 3}, {3, 6, 3}, {-3, 6, 3}, {-3, 0, 3}, wall);      // +z
  add_quad(scene, {-3, 0, 3}, {-3, 6, 3}, {-3, 6, -3}, {-3, 0, -3}, wall);  // -x
  add_quad(scene, {3, 0, -3}, {3, 6, -3}, {3, 6, 3}, {3, 0, 3}, wall);      // +x
  add_horizontal(scene, -1, 1, -1, 1, 9, /*up=*/false, lamp);
  scene.commit();
  std::vector<vec3> points;
  for (float y : {1.0f, 3.0f, 5.0f})
    for (float x : {-2.0f, 0.5f, 2.2f})
      for (float z : {-1.5f, 1.8f}) points.push_back({x, y, z});
  points.push_back({5, 2, 0});  // outside, every direction kept
  for (ValidityRule rule : {ValidityRule::kPaired, ValidityRule::kTwoSided, ValidityRule::kWOnly}) {
    Job job = make_job(Product::kIrradiance, 30.0, 8, {1}, 0, kSamples);
    job.lighting.sky.radiance = vec3(0.02f);
    job.settings.validity = rule;
    job.settings.sample_emitters = true;
    const std::vector<PointEstimate> nee = estimate_points(scene, job, points, kSamples);
    job.settings.sample_emitters = false;
    const std::vector<PointEstimate> hits = estimate_points(scene, job, points, kSamples);
    double d = 0, se2 = 0, total = 0;
    for (size_t i = 0; i < points.size(); ++i) {
      ASSERT_GT(nee[i].valid, 0);
      ASSERT_EQ(nee[i].valid, hits[i].valid);  // the same samples are kept
      const double a = luminance(nee[i].mean), b = luminance(hits[i].mean);
      const double s2 = std::pow(luminance(nee[i].standard_error), 2) + std::pow(luminance(hits[i].standard_error), 2);
      d += a - b;
      se2 += s2;
      total += b;
    }
    const double z = d / std::sqrt(se2);
    std::printf("rule %d: sum of A %.4f with emitter sampling, %.4f by chance hits (%+.2f %%, z %+.2f)\n",
                static_cast<int>(rule), total + d, total, 100 * d / total, z);
    EXPECT_LT(std::abs(z), 4.0);
    EXPECT_LT(std::abs(d / total), 0.08);
  }
}

}  // namespace bakefarm
