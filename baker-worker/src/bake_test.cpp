// Determinism: tiling and thread count never change a bit.
#include "bake.h"
#include "exr_io.h"
#include "test_scenes.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

namespace bakefarm {

using testing::bake_tiled;

namespace {

void build_street(Scene& scene) {
  Material ground, wall, sign;
  ground.albedo = vec3(0.3f);
  wall.albedo = vec3(0.6f, 0.5f, 0.4f);
  sign.emission = vec3(20, 5, 2);
  sign.albedo = vec3(0.1f);
  testing::add_ground(scene, 200, 0, ground);
  testing::add_box(scene, vec3(-10, 0, -10), vec3(-2, 15, 10), wall);
  testing::add_box(scene, vec3(2, 0, -6), vec3(9, 8, 3), wall);
  testing::add_box(scene, vec3(1.5f, 3, 4), vec3(2, 4, 6), sign);
}

Job street_job(Product product) {
  Job job = testing::make_job(product, 16.0, 32, {1, 5, 12}, 0, 16);
  job.lighting.sky.type = SkySpec::Type::kGradient;
  job.lighting.sky.zenith = vec3(0.3f, 0.5f, 1.0f);
  job.lighting.sky.horizon = vec3(0.8f);
  job.lighting.sky.ground = vec3(0.1f);
  Sun sun;
  sun.direction = glm::normalize(vec3(0.4f, 0.7f, -0.5f));
  sun.irradiance = vec3(900, 850, 800);
  sun.angular_radius = 0.005f;
  job.lighting.sun = sun;
  job.lighting.point_lights.push_back({vec3(0, 3, 0), vec3(50)});
  return job;
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

TEST(Determinism, TilingAndThreadsGiveIdenticalBits) {
  Scene scene;
  build_street(scene);
  scene.commit();
  for (Product product : {Product::kIrradiance, Product::kAo, Product::kHeight}) {
    Job job = street_job(product);
    TileResult reference;
    {
      ThreadSetup one(1);
      reference = bake_tiled(scene, job, 1);
    }
    for (int threads : {1, 2}) {
      ThreadSetup setup(threads);
      for (int n : {1, 4, 16}) {
        TileResult t = bake_tiled(scene, job, n);
        EXPECT_EQ(t.value, reference.value) << product_name(product) << " tiles " << n << " threads " << threads;
        EXPECT_EQ(t.variance, reference.variance);
        EXPECT_EQ(t.valid, reference.valid);
      }
    }
  }
}

TEST(Determinism, TwoRunsWriteIdenticalFiles) {
  Scene scene;
  build_street(scene);
  scene.commit();
  Job job = street_job(Product::kIrradiance);
  auto dir = std::filesystem::temp_directory_path() / "bakefarm_bake_test";
  std::filesystem::create_directories(dir);
  std::string a = (dir / "a.exr").string(), b = (dir / "b.exr").string();
  write_tile_exr(a, job, bake_tile(scene, job));
  write_tile_exr(b, job, bake_tile(scene, job));
  EXPECT_EQ(read_bytes(a), read_bytes(b));
  EXPECT_GT(read_bytes(a).size(), 100u);
}

TEST(Stability, NoNanOrInfWithBrightTinyLightsAndGrazingSun) {
  Scene scene;
  build_street(scene);
  scene.commit();
  Job job = street_job(Product::kIrradiance);
  job.lighting.point_lights = {{vec3(0.01f, 1.0f, 0.0f), vec3(1e7f)}};  // tiny and very bright
  job.lighting.sun->direction = glm::normalize(vec3(1, 0.0175f, 0));  // 1 degree
  TileResult t = bake_tile(scene, job);
  for (float v : t.value) EXPECT_TRUE(std::isfinite(v));
  for (float v : t.variance) EXPECT_TRUE(std::isfinite(v));
}

}  // namespace bakefarm
