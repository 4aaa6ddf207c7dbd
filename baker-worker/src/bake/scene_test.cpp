#include "bake/scene.h"
#include "bake/test_scenes.h"
#include "util/check.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

namespace bakefarm {

namespace {
std::string temp_file(const std::string& name, const std::string& content) {
  auto dir = std::filesystem::temp_directory_path() / "bakefarm_scene_test";
  std::filesystem::create_directories(dir);
  auto path = (dir / name).string();
  std::ofstream(path, std::ios::binary) << content;
  return path;
}
}  // namespace

TEST(Scene, RejectsNanVertices) {
  Scene scene;
  std::vector<vec3> p = {{0, 0, 0}, {1, 0, 0}, {0, NAN, 1}};
  try {
    scene.add_mesh(p, {0, 1, 2}, Material{}, "city.glb");
    FAIL() << "accepted a NaN vertex";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), "city.glb");
    EXPECT_NE(std::string(e.what()).find("vertex 2"), std::string::npos) << e.what();
  }
}

TEST(Scene, DropsDegenerateTriangles) {
  Scene scene;
  std::vector<vec3> p = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {0, 0, 0}, {0, 0, 1}, {1, 0, 0}};
  scene.add_mesh(p, {0, 1, 2, 0, 0, 0, 3, 4, 5}, Material{}, "m");
  scene.commit();
  EXPECT_EQ(scene.triangle_count(), 1u);
  EXPECT_EQ(scene.stats().degenerate_dropped, 2u);
}

TEST(Scene, FrontAndBackFaces) {
  Scene scene;
  testing::add_box(scene, vec3(-1), vec3(1), Material{});
  scene.commit();
  SurfaceHit outside = scene.intersect(vec3(0, 5, 0), vec3(0, -1, 0));
  ASSERT_TRUE(outside.hit);
  EXPECT_FALSE(outside.back_face);
  EXPECT_NEAR(outside.t, 4.0f, 1e-5f);
  EXPECT_NEAR(outside.normal.y, 1.0f, 1e-6f);
  SurfaceHit inside = scene.intersect(vec3(0, 0, 0), vec3(0, -1, 0));
  ASSERT_TRUE(inside.hit);
  EXPECT_TRUE(inside.back_face);
  EXPECT_TRUE(scene.occluded(vec3(0, 5, 0), vec3(0, -1, 0)));
  EXPECT_FALSE(scene.occluded(vec3(0, 5, 0), vec3(0, 1, 0)));
}

TEST(Scene, MalformedFilesNameTheFile) {
  for (const auto& [name, content] : std::vector<std::pair<std::string, std::string>>{
           {"garbage.glb", "this is not a glb"},
           {"empty.glb", ""},
           {"bad.gltf", "{\"asset\": {\"version\": \"2.0\"}, \"meshes\": [ {"},
           {"x.fbx", "fbx"}}) {
    std::string path = temp_file(name, content);
    Scene scene;
    try {
      scene.load_file(path);
      FAIL() << "accepted " << name;
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), path);
    }
  }
  Scene scene;
  EXPECT_THROW(scene.load_file("/nonexistent/zone.glb"), InputError);
}

TEST(Scene, LoadsTheCornellBoxObj) {
  const std::string found = std::string(BAKEFARM_SHARED_DIR) + "/scenes/cornell/CornellBox-Original.obj";
  ASSERT_TRUE(std::filesystem::exists(found)) << found;
  Scene scene;
  scene.load_file(found);
  scene.commit();
  EXPECT_GT(scene.triangle_count(), 20u);
  // A ray down from the centre of the room meets the floor's front face.
  vec3 centre = 0.5f * (scene.bounds_min() + scene.bounds_max());
  SurfaceHit down = scene.intersect(centre, vec3(0, -1, 0));
  ASSERT_TRUE(down.hit);
  EXPECT_FALSE(down.back_face);
}

}  // namespace bakefarm
