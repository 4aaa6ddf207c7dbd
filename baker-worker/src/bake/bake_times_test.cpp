// Times of day in one pass: each time's tile from the joint pass has the bytes of its job alone,
// and the pass traces fewer rays than the jobs one by one (bake.h, integrators.h).
#include "bake/bake.h"
#include "bake/test_scenes.h"
#include "util/scratch_dir.h"

#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>

namespace bakefarm {
namespace {

using testing::add_street;
using testing::street_job;

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

void expect_same_tile(const TileResult& joint, const TileResult& alone, const std::string& what) {
  EXPECT_TRUE(same_bits(joint.value, alone.value)) << what << ": value";
  EXPECT_TRUE(same_bits(joint.variance, alone.variance)) << what << ": variance";
  EXPECT_TRUE(same_bits(joint.error, alone.error)) << what << ": error";
  EXPECT_TRUE(same_bits(joint.valid, alone.valid)) << what << ": valid";
  EXPECT_TRUE(same_bits(joint.count, alone.count)) << what << ": count";
}

// A lat-long EXR sky: dim blue above, a bright 4 x 4 texel sun, dark ground below.
std::string write_envmap() {
  namespace fs = std::filesystem;
  static const fs::path dir = scratch_dir("times");
  const std::string path = (dir / "sky.exr").string();
  const int width = 64, height = 32;
  std::vector<float> px(static_cast<size_t>(width) * height * 3);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      float* p = &px[(static_cast<size_t>(y) * width + x) * 3];
      const bool sun = x / 4 == 3 && y / 4 == 1;
      p[0] = sun ? 2000.0f : y < height / 2 ? 0.4f : 0.05f;
      p[1] = sun ? 1900.0f : y < height / 2 ? 0.6f : 0.05f;
      p[2] = sun ? 1700.0f : y < height / 2 ? 1.0f : 0.05f;
    }
  auto out = OIIO::ImageOutput::create(path);
  OIIO::ImageSpec spec(width, height, 3, OIIO::TypeDesc::FLOAT);
  EXPECT_TRUE(out && out->open(path, spec) && out->write_image(OIIO::TypeDesc::FLOAT, px.data()) && out->close());
  return path;
}

// The street (with its emissive sign) at noon, at a low sun, at night (no sun: point and spot
// lights, the sign) and under an envmap sky, as the times of one job.
Job street_times(int samples) {
  Job job = street_job(Product::kIrradiance, samples, 0.02f);
  job.tile = {4, 6, 10, 8};
  LightingSpec noon = job.lighting, low = job.lighting, night, envmap;
  low.sun->direction = glm::normalize(vec3(-0.9f, 0.14f, 0.3f));
  low.sun->irradiance = vec3(350, 220, 130);
  low.sun->angular_radius = 0;  // a point sun draws no numbers of its own
  low.point_lights.clear();
  night.sky.type = SkySpec::Type::kGradient;
  night.sky.zenith = vec3(0.001f);
  night.sky.horizon = vec3(0.004f);
  night.sky.ground = vec3(0.0005f);
  night.point_lights = {{vec3(0, 3, 0), vec3(50)}, {vec3(-1, 4, 8), vec3(30, 20, 10)}};
  night.spot_lights.push_back({vec3(5, 9, -2), vec3(0, -1, 0), vec3(200), 0.6f, 0.8f});
  envmap.sky.type = SkySpec::Type::kEnvmap;
  envmap.sky.envmap_path = write_envmap();
  envmap.sky.envmap_rotation = 0.3f;
  job.times = {{"noon", noon}, {"low", low}, {"night", night}, {"envmap", envmap}};
  job.lighting = noon;
  return job;
}

void expect_joint_equals_alone(const Job& job, const std::string& what) {
  Scene scene;
  add_street(scene);
  scene.commit();
  const std::vector<TileResult> joint = bake_tile_times(scene, job);
  ASSERT_EQ(joint.size(), job.times.size());
  for (size_t t = 1; t < joint.size(); ++t)  // the times differ: each got its own lighting
    EXPECT_FALSE(same_bits(joint[t].value, joint[0].value)) << what << ", " << job.times[t].job_id;
  uint64_t alone_rays = 0;
  for (size_t t = 0; t < job.times.size(); ++t) {
    const TileResult alone = bake_tile(scene, time_job(job, t));
    expect_same_tile(joint[t], alone, what + ", " + job.times[t].job_id);
    alone_rays += alone.intersect_rays + alone.occluded_rays;
  }
  const uint64_t joint_rays = joint[0].intersect_rays + joint[0].occluded_rays;
  std::printf("%s: %zu times, %llu rays in one pass, %llu one by one (%.2fx)\n", what.c_str(), job.times.size(),
              static_cast<unsigned long long>(joint_rays), static_cast<unsigned long long>(alone_rays),
              static_cast<double>(alone_rays) / joint_rays);
  EXPECT_LT(joint_rays, alone_rays);
}

}  // namespace

TEST(TimesOfDay, EachTimeOfOnePassHasTheBytesOfItsJobAlone) {
  expect_joint_equals_alone(street_times(64), "fixed 64 samples");
}

TEST(TimesOfDay, AdaptiveStoppingIsPerTime) {
  // Each time stops at its own check; the texel samples on until the last has stopped.
  Job job = street_times(256);
  job.settings.target_rel_error = 0.05;
  job.settings.min_samples = 32;
  expect_joint_equals_alone(job, "adaptive to 5 %");
}

TEST(TimesOfDay, DirectTermAndOtherValidityRulesToo) {
  Job job = street_times(33);  // odd: the paired rule's last sample is judged alone
  job.settings.include_direct = true;
  expect_joint_equals_alone(job, "include_direct, paired");
  job.settings.validity = ValidityRule::kWOnly;
  job.settings.error_batches = 1;
  expect_joint_equals_alone(job, "include_direct, w_only, one batch");
}

TEST(TimesOfDay, LightConnectionsToo) {
  // The connections draw from a stream of their own, the same for every time, and an emitter's
  // connection has the same geometry at every time: each time's bytes are those of its job alone
  // (the street's sign makes every time connect; a lighting without local lights or emitters
  // keeps its bytes: LightConnections.AddNothingInsideSolidsOrWithoutLocalLights).
  Job job = street_times(64);
  job.settings.lights_by_contribution = true;
  job.settings.emitters_by_contribution = true;
  job.settings.light_connections = true;
  expect_joint_equals_alone(job, "light connections");
}

TEST(TimesOfDay, CacheEstimatorSharesTheFirstRay) {
  Job job = street_times(32);
  job.settings.estimator = "cache";
  job.settings.cache_samples = 4;
  expect_joint_equals_alone(job, "cache");
}

TEST(TimesOfDay, AJobWithOneTimeIsTheJobWithItsLighting) {
  Job job = street_times(16);
  job.times.resize(1);
  job.job_id = "other";
  Scene scene;
  add_street(scene);
  scene.commit();
  Job plain = job;
  plain.times.clear();
  expect_same_tile(bake_tile_times(scene, job)[0], bake_tile(scene, plain), "one time");
  EXPECT_EQ(time_job(job, 0).job_id, "noon");
}

}  // namespace bakefarm
