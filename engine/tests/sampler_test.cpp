// Unit tests of engine/bakefarm_sampler.h on synthetic levels (the agreement with the Python
// sampler on a real texture is tests/test_sampler_cpp.py).
#include "bakefarm_sampler.h"

#include <gtest/gtest.h>

#include <vector>

namespace {

struct Chain {
  std::vector<std::vector<float>> data;
  std::vector<bakefarm::LevelView> views;
  // level k: size >> k texels, value = k * 100 + x + 10 * y (one channel repeated 4 times)
  explicit Chain(int size, int n) {
    data.resize(n);
    for (int k = 0; k < n; ++k) {
      const int s = std::max(1, size >> k);
      data[k].resize(std::size_t(s) * s * 4);
      for (int y = 0; y < s; ++y)
        for (int x = 0; x < s; ++x)
          for (int c = 0; c < 4; ++c) data[k][(std::size_t(y) * s + x) * 4 + c] = float(k * 100 + x + 10 * y);
    }
    for (int k = 0; k < n; ++k) views.push_back({data[k].data(), std::max(1, size >> k), 4});
  }
};

bakefarm::ZoneMapping mapping() {
  bakefarm::ZoneMapping m;
  m.x0 = -8.f; m.z0 = -8.f; m.x1 = 8.f; m.z1 = 8.f;
  m.num_levels = 3;
  m.heights[0] = 1.f; m.heights[1] = 3.f; m.heights[2] = 7.f;
  return m;
}

}  // namespace

TEST(Sampler, LodIsPiecewiseLinearAndClamped) {
  const auto m = mapping();
  EXPECT_FLOAT_EQ(bakefarm::zone_lod(m, -5.f), 0.f);
  EXPECT_FLOAT_EQ(bakefarm::zone_lod(m, 1.f), 0.f);
  EXPECT_FLOAT_EQ(bakefarm::zone_lod(m, 2.f), 0.5f);
  EXPECT_FLOAT_EQ(bakefarm::zone_lod(m, 3.f), 1.f);
  EXPECT_FLOAT_EQ(bakefarm::zone_lod(m, 6.f), 1.75f);
  EXPECT_FLOAT_EQ(bakefarm::zone_lod(m, 7.f), 2.f);
  EXPECT_FLOAT_EQ(bakefarm::zone_lod(m, 1000.f), 2.f);
}

TEST(Sampler, TexelCentresReturnTexels) {
  const auto m = mapping();
  Chain c(16, 3);
  // level 0 texel (x=3, y=5) centre: x = -8 + 3.5, z = -8 + 5.5; at y = h_0
  EXPECT_FLOAT_EQ(bakefarm::sample(m, c.views.data(), glm::vec3(-4.5f, 1.f, -2.5f)).x, 53.f);
  // level 1 (8x8, 2 m texels), texel (1, 2) at y = h_1
  EXPECT_FLOAT_EQ(bakefarm::sample(m, c.views.data(), glm::vec3(-8.f + 3.f, 3.f, -8.f + 5.f)).x, 121.f);
}

TEST(Sampler, ClampsAtBorders) {
  const auto m = mapping();
  Chain c(16, 3);
  EXPECT_FLOAT_EQ(bakefarm::sample(m, c.views.data(), glm::vec3(-100.f, 1.f, -100.f)).x, 0.f);
  EXPECT_FLOAT_EQ(bakefarm::sample(m, c.views.data(), glm::vec3(100.f, 1.f, 100.f)).x, 15.f + 150.f);
  EXPECT_FLOAT_EQ(bakefarm::sample(m, c.views.data(), glm::vec3(1e30f, 1.f, -1e30f)).x, 15.f);
}

TEST(Sampler, TrilinearBlendsBracketingLevels) {
  const auto m = mapping();
  Chain c(16, 3);
  const glm::vec3 p(-4.5f, 2.f, -2.5f);  // lod 0.5
  float lod = -1.f;
  const float v = bakefarm::sample(m, c.views.data(), p, &lod).x;
  EXPECT_FLOAT_EQ(lod, 0.5f);
  const glm::vec2 uv = bakefarm::zone_uv(m, p);
  const float a = bakefarm::bilinear(c.views[0], uv).x, b = bakefarm::bilinear(c.views[1], uv).x;
  EXPECT_FLOAT_EQ(v, 0.5f * a + 0.5f * b);
}

TEST(Sampler, ContinuousInHeight) {
  const auto m = mapping();
  Chain c(16, 3);
  float prev = bakefarm::sample(m, c.views.data(), glm::vec3(0.3f, 0.f, -1.7f)).x;
  for (int i = 1; i <= 1000; ++i) {
    const float y = 0.01f * float(i);
    const float v = bakefarm::sample(m, c.views.data(), glm::vec3(0.3f, y, -1.7f)).x;
    EXPECT_LT(std::abs(v - prev), 1.f) << "jump at y = " << y;
    prev = v;
  }
}
