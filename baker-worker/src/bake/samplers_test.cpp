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

namespace bakefarm {

TEST(Samplers, PairsOfAReversedIndexAreThoseOfTheFourReversalForm) {
  // sample_2d as first written (five bit reversals a pair): the shortcuts keep every bit.
  auto reference = [](uint64_t key, uint32_t pair, uint32_t index) {
    uint64_t h = hash_combine(key, pair);
    uint32_t i = nested_uniform_scramble(index, static_cast<uint32_t>(h));
    return Sample2{to_unit_float(nested_uniform_scramble(sobol_dim0(i), static_cast<uint32_t>(h >> 32))),
                   to_unit_float(nested_uniform_scramble(sobol_dim1(i), static_cast<uint32_t>(mix64(h))))};
  };
  for (uint64_t key : {0ull, 7ull, 0x9e3779b97f4a7c15ull})
    for (uint32_t pair = 0; pair < 40; ++pair)
      for (uint32_t index : {0u, 1u, 2u, 3u, 63u, 64u, 1000u, 65537u, 0x12345678u, 0xFFFFFFFFu}) {
        const Sample2 a = sample_2d(key, pair, index), b = reference(key, pair, index);
        EXPECT_EQ(a.u0, b.u0) << key << " " << pair << " " << index;
        EXPECT_EQ(a.u1, b.u1) << key << " " << pair << " " << index;
        EXPECT_EQ(sobol_dim1_reversed(index), reverse_bits(sobol_dim1(index)));
      }
}

TEST(Samplers, AReservedSlotDrawnLaterIsTheSlotDrawnInOrder) {
  for (bool random : {false, true}) {
    SampleStream in_order(42, 5, random), lazy(42, 5, random);
    const Sample2 a0 = in_order.next_2d(), a1 = in_order.next_2d(), a2 = in_order.next_2d();
    const Sample2 b0 = lazy.next_2d();
    const uint32_t slot = lazy.reserve();
    const Sample2 b2 = lazy.next_2d();
    const Sample2 b1 = lazy.at(slot);
    EXPECT_EQ(a0.u0, b0.u0);
    EXPECT_EQ(a1.u0, b1.u0);
    EXPECT_EQ(a1.u1, b1.u1);
    EXPECT_EQ(a2.u1, b2.u1);
    EXPECT_EQ(lazy.u0_at(slot), a1.u0);
    EXPECT_EQ(lazy.u1_at(slot), a1.u1);
    EXPECT_EQ(SampleStream(9, 3, random).next_2d().u1,
              (random ? SampleStream(9, 3, true) : SampleStream(9, 3)).at(0).u1);
  }
}

}  // namespace bakefarm
