// Determinism: tiling and thread count never change a bit.
#include "bake/bake.h"
#include "bake/exr_io.h"
#include "bake/test_scenes.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

namespace bakefarm {

using testing::bake_tiled;

namespace {

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace

TEST(Determinism, TilingAndThreadsGiveIdenticalBits) {
  Scene scene;
  testing::add_street(scene);
  scene.commit();
  for (Product product : {Product::kIrradiance, Product::kAo, Product::kHeight}) {
    Job job = testing::street_job(product, 16, 0.005f);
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
  testing::add_street(scene);
  scene.commit();
  Job job = testing::street_job(Product::kIrradiance, 16, 0.005f);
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
  testing::add_street(scene);
  scene.commit();
  Job job = testing::street_job(Product::kIrradiance, 16, 0.005f);
  job.lighting.point_lights = {{vec3(0.01f, 1.0f, 0.0f), vec3(1e7f)}};  // tiny and very bright
  job.lighting.sun->direction = glm::normalize(vec3(1, 0.0175f, 0));    // 1 degree
  TileResult t = bake_tile(scene, job);
  for (float v : t.value) EXPECT_TRUE(std::isfinite(v));
  for (float v : t.variance) EXPECT_TRUE(std::isfinite(v));
}

}  // namespace bakefarm
