#include "bake/samplers.h"

#include <gtest/gtest.h>

#include <cmath>
#include <set>

namespace bakefarm {

TEST(Samplers, SobolDim1MatchesKnownPoints) {
  // The second Sobol dimension in index (not Gray-code) order.
  const double expected[] = {0, 0.5, 0.75, 0.25, 0.625, 0.125, 0.375, 0.875};
  for (uint32_t i = 0; i < 8; ++i) EXPECT_DOUBLE_EQ(sobol_dim1(i) * 0x1p-32, expected[i]) << i;
}

TEST(Samplers, ScrambledPairsAreStratifiedForPowersOfTwo) {
  // 2^m points of each scrambled pair: every elementary interval of area 2^-m holds one point.
  for (uint64_t key : {1ull, 99ull, 123456789ull}) {
    for (uint32_t pair : {0u, 1u, 7u}) {
      const int m = 6, n = 1 << m;
      for (int split = 0; split <= m; ++split) {
        std::set<std::pair<int, int>> cells;
        for (int i = 0; i < n; ++i) {
          Sample2 s = sample_2d(key, pair, i);
          ASSERT_GE(s.u0, 0.0f);
          ASSERT_LT(s.u0, 1.0f);
          ASSERT_GE(s.u1, 0.0f);
          ASSERT_LT(s.u1, 1.0f);
          cells.insert({static_cast<int>(s.u0 * (1 << split)), static_cast<int>(s.u1 * (1 << (m - split)))});
        }
        EXPECT_EQ(cells.size(), static_cast<size_t>(n)) << "key " << key << " pair " << pair << " split " << split;
      }
    }
  }
}

TEST(Samplers, StreamsDependOnlyOnTheirKey) {
  uint64_t a = texel_key(5, Product::kIrradiance, 2, 10, 20);
  EXPECT_EQ(a, texel_key(5, Product::kIrradiance, 2, 10, 20));
  EXPECT_NE(a, texel_key(5, Product::kIrradiance, 2, 20, 10));
  EXPECT_NE(a, texel_key(5, Product::kAo, 2, 10, 20));
  EXPECT_NE(a, texel_key(6, Product::kIrradiance, 2, 10, 20));
  SampleStream s1(a, 3), s2(a, 3);
  for (int d = 0; d < 10; ++d) {
    Sample2 x = s1.next_2d(), y = s2.next_2d();
    EXPECT_EQ(x.u0, y.u0);
    EXPECT_EQ(x.u1, y.u1);
  }
}

TEST(Samplers, PairsAreDecorrelated) {
  // Correlation between pair 0 and pair 1 across samples of one stream stays near zero.
  const int n = 4096;
  double sxy = 0, sx = 0, sy = 0, sxx = 0, syy = 0;
  for (int i = 0; i < n; ++i) {
    double x = sample_2d(42, 0, i).u0, y = sample_2d(42, 1, i).u0;
    sx += x;
    sy += y;
    sxy += x * y;
    sxx += x * x;
    syy += y * y;
  }
  double cov = sxy / n - sx / n * sy / n;
  double corr = cov / std::sqrt((sxx / n - sx * sx / n / n) * (syy / n - sy * sy / n / n));
  EXPECT_LT(std::abs(corr), 0.05);
}

}  // namespace bakefarm

namespace bakefarm {

TEST(Samplers, TableSobolMatchesTheBitLoop) {
  auto reference = [](uint32_t index) {
    uint32_t result = 0, v = 1u << 31;
    for (; index; index >>= 1, v ^= v >> 1)
      if (index & 1) result ^= v;
    return result;
  };
  for (uint32_t i : {0u, 1u, 2u, 3u, 255u, 256u, 65535u, 0x12345678u, 0xFFFFFFFFu})
    EXPECT_EQ(sobol_dim1(i), reference(i)) << i;
  for (uint32_t x : {0u, 1u, 0x80000000u, 0x12345678u}) EXPECT_EQ(reverse_bits(reverse_bits(x)), x);
  EXPECT_EQ(reverse_bits(1u), 0x80000000u);
  EXPECT_EQ(reverse_bits(0x12345678u), 0x1E6A2C48u);
}

}  // namespace bakefarm
