// scene_cache_test.cpp: scenes kept across jobs, and a bake that can be cancelled.
#include "bake/bake.h"
#include "bake/test_scenes.h"
#include "worker/scene_cache.h"

#include <gtest/gtest.h>

namespace bakefarm {
namespace {

using testing::write_ground_obj;

Job job_with(const std::vector<std::string>& files) {
  Job job = testing::make_job(Product::kAo, 8.0, 16, {1, 4}, 0, 4);
  for (const auto& f : files) job.zone.geometry.push_back({f, ""});
  return job;
}

TEST(SceneCache, KeepsTheLastZonesLeastRecentlyUsed) {
  SceneCache cache(2);
  Job a = job_with({write_ground_obj("a.obj")}), b = job_with({write_ground_obj("b.obj")}),
      c = job_with({write_ground_obj("c.obj")});
  auto sa = cache.get(a);
  EXPECT_EQ(cache.get(a), sa);  // same zone: same BVH
  cache.get(b);
  EXPECT_EQ(cache.get(a), sa);  // two zones fit
  EXPECT_EQ(cache.loads(), 2u);
  cache.get(c);  // evicts b (least recently used), keeps a
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_EQ(cache.get(a), sa);
  cache.get(b);
  EXPECT_EQ(cache.loads(), 4u);
  EXPECT_GT(sa->triangle_count(), 0u);  // an evicted scene stays valid while someone holds it
}

TEST(SceneCache, HashIsPartOfTheKey) {
  SceneCache cache(1);
  std::string f = write_ground_obj("h.obj");
  Job a = job_with({f}), b = job_with({f});
  b.zone.geometry[0].sha256 = "other";
  cache.get(a);
  cache.get(b);
  EXPECT_EQ(cache.loads(), 2u);
}

TEST(BakeCancel, CancelledBakeStopsAndSaysSo) {
  Scene scene;
  testing::add_ground(scene, 50, 0, Material{});
  scene.commit();
  Job job = testing::make_job(Product::kAo, 8.0, 64, {1, 4}, 0, 64);
  std::atomic<bool> cancel{false};
  int rows_seen = 0;
  TileResult full = bake_tile(scene, job, {}, &cancel);
  EXPECT_FALSE(full.cancelled);
  TileResult stopped = bake_tile(
      scene, job,
      [&](int rows) {
        rows_seen = std::max(rows_seen, rows);
        if (rows >= 2) cancel = true;
      },
      &cancel);
  EXPECT_TRUE(stopped.cancelled);
  EXPECT_LT(rows_seen, job.tile.height);
  // Without a flag, or with one never set, the bits are those of a plain bake.
  TileResult plain = bake_tile(scene, job);
  EXPECT_EQ(plain.value, full.value);
  EXPECT_EQ(plain.count, full.count);
}

}  // namespace
}  // namespace bakefarm
