// samplers.h: deterministic, well-stratified sample sequences.
//
// Every texel's samples depend only on (bake seed, product, level, texel, sample index): the
// texel key hashes those, and sample i of dimension pair d is point i of a 2D Sobol (0,2)-sequence
// with hash-based Owen scrambling and an Owen-scrambled index per pair (Burley 2020, "Practical
// Hash-based Owen Scrambling"). Pairs are decorrelated by their own seeds ("padding"), so any
// number of dimensions is available and each 2D projection stays stratified for 2^m samples.
#pragma once

#include <cstdint>

namespace bakefarm {

constexpr uint32_t reverse_bits(uint32_t x) {
  x = __builtin_bswap32(x);  // bytes reversed; now the bits within each byte
  x = ((x >> 1) & 0x55555555u) | ((x & 0x55555555u) << 1);
  x = ((x >> 2) & 0x33333333u) | ((x & 0x33333333u) << 2);
  return ((x >> 4) & 0x0F0F0F0Fu) | ((x & 0x0F0F0F0Fu) << 4);
}

// 64-bit mix (SplitMix64 finaliser): a good avalanche for combining keys.
inline uint64_t mix64(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}
inline uint64_t hash_combine(uint64_t seed, uint64_t v) {
  return mix64(seed ^ (v + 0x9e3779b97f4a7c15ull + (seed << 6) + (seed >> 2)));
}

enum class Product : uint32_t { kIrradiance = 1, kAo = 2, kHeight = 3 };

// The identity of one texel's sample stream.
inline uint64_t texel_key(uint64_t bake_seed, Product product, int level, int ix, int iy) {
  uint64_t k = hash_combine(mix64(bake_seed), static_cast<uint32_t>(product));
  k = hash_combine(k, static_cast<uint32_t>(level));
  k = hash_combine(k, static_cast<uint32_t>(ix));
  return hash_combine(k, static_cast<uint32_t>(iy));
}

inline uint32_t laine_karras_permutation(uint32_t x, uint32_t seed) {
  x += seed;
  x ^= x * 0x6c50b47cu;
  x ^= x * 0xb82f1e52u;
  x ^= x * 0xc7afe638u;
  x ^= x * 0x8d22f6e6u;
  return x;
}
inline uint32_t nested_uniform_scramble(uint32_t x, uint32_t seed) {
  return reverse_bits(laine_karras_permutation(reverse_bits(x), seed));
}

// The first two Sobol dimensions: van der Corput, and the (x+1) polynomial dimension.
inline uint32_t sobol_dim0(uint32_t index) {
  return reverse_bits(index);
}

// Dimension 1's generator matrix applied a byte at a time: table[b][v] is the XOR of the
// direction numbers of the set bits of v, for the bits 8b..8b+7 of the index.
// `reversed` holds the same entries with their bits reversed (reversal commutes with XOR), for
// the scramble that takes dimension 1 reversed.
struct SobolDim1Tables {
  uint32_t table[4][256];
  uint32_t reversed[4][256];
  constexpr SobolDim1Tables() : table(), reversed() {
    uint32_t direction[32] = {};
    uint32_t v = 1u << 31;
    for (int bit = 0; bit < 32; ++bit, v ^= v >> 1) direction[bit] = v;
    for (int b = 0; b < 4; ++b)
      for (int byte = 0; byte < 256; ++byte) {
        uint32_t x = 0;
        for (int k = 0; k < 8; ++k)
          if (byte & (1 << k)) x ^= direction[8 * b + k];
        table[b][byte] = x;
        reversed[b][byte] = reverse_bits(x);
      }
  }
};
inline constexpr SobolDim1Tables kSobolDim1{};

inline uint32_t sobol_dim1(uint32_t index) {
  return kSobolDim1.table[0][index & 0xFF] ^ kSobolDim1.table[1][(index >> 8) & 0xFF] ^
         kSobolDim1.table[2][(index >> 16) & 0xFF] ^ kSobolDim1.table[3][index >> 24];
}

// reverse_bits(sobol_dim1(index)), without the reversal.
inline uint32_t sobol_dim1_reversed(uint32_t index) {
  return kSobolDim1.reversed[0][index & 0xFF] ^ kSobolDim1.reversed[1][(index >> 8) & 0xFF] ^
         kSobolDim1.reversed[2][(index >> 16) & 0xFF] ^ kSobolDim1.reversed[3][index >> 24];
}

inline float to_unit_float(uint32_t x) {
  // 24 high bits so the result is exactly representable and strictly below 1.
  return static_cast<float>(x >> 8) * 0x1p-24f;
}

struct Sample2 {
  float u0, u1;
};

// sample_2d (below) of the index whose bits are `reversed_index`: a stream draws all its pairs
// at one index, so it reverses the index once. The same numbers as sample_2d.
// Its two numbers apart (a slot whose second number is needed only sometimes): h is
// hash_combine(key, pair), i the scrambled index.
inline uint32_t scrambled_index(uint64_t h, uint32_t reversed_index) {
  // nested_uniform_scramble(index, seed_index) with the index reversed beforehand.
  return reverse_bits(laine_karras_permutation(reversed_index, static_cast<uint32_t>(h)));
}
inline float sample_u0(uint64_t h, uint32_t i) {
  // nested_uniform_scramble(sobol_dim0(i)) without the two reversals that cancel.
  return to_unit_float(reverse_bits(laine_karras_permutation(i, static_cast<uint32_t>(h >> 32))));
}
inline float sample_u1(uint64_t h, uint32_t i) {
  // nested_uniform_scramble(sobol_dim1(i)) with the first reversal in the table.
  return to_unit_float(reverse_bits(laine_karras_permutation(sobol_dim1_reversed(i), static_cast<uint32_t>(mix64(h)))));
}
inline Sample2 sample_2d_of_reversed(uint64_t key, uint32_t pair, uint32_t reversed_index) {
  const uint64_t h = hash_combine(key, pair);
  const uint32_t i = scrambled_index(h, reversed_index);
  return {sample_u0(h, i), sample_u1(h, i)};
}

// Point `index` of the scrambled 2D sequence for dimension pair `pair` of stream `key`.
inline Sample2 sample_2d(uint64_t key, uint32_t pair, uint32_t index) {
  return sample_2d_of_reversed(key, pair, reverse_bits(index));
}

// One texel's stream: sample index fixed, dimension pairs drawn in order.
// With `random`, independent hashed uniforms instead (a sampler variant for the benchmarks).
class SampleStream {
 public:
  SampleStream(uint64_t key, uint32_t index, bool random = false)
      : key_(key), index_(index), reversed_index_(reverse_bits(index)), random_(random) {}
  Sample2 next_2d() { return at(pair_++); }
  float next_1d() { return next_2d().u0; }
  // Passes over the next pair without computing it (a slot nobody uses this time): the pairs
  // after it are the same as if it had been drawn.
  Sample2 skip() {
    ++pair_;
    return {0, 0};
  }
  // Passes over the next pair and returns its slot, for at() to compute later or never (a slot
  // used only on some paths: a path vertex's emitter point, needed when the emitter pick says so).
  uint32_t reserve() { return pair_++; }
  // A stream of its own for the same sample (another estimator's numbers, which must not move
  // this stream's slots).
  SampleStream derived(uint64_t salt) const { return SampleStream(hash_combine(key_, salt), index_, random_); }
  // The pair in `slot`: what next_2d() would have returned there.
  Sample2 at(uint32_t slot) const {
    if (random_) {
      uint64_t h = hash_combine(hash_combine(key_, index_), slot);
      return {to_unit_float(static_cast<uint32_t>(h)), to_unit_float(static_cast<uint32_t>(h >> 32))};
    }
    return sample_2d_of_reversed(key_, slot, reversed_index_);
  }
  // at(slot).u0 and at(slot).u1 alone, each without the other's work.
  float u0_at(uint32_t slot) const {
    if (random_) return at(slot).u0;
    const uint64_t h = hash_combine(key_, slot);
    return sample_u0(h, scrambled_index(h, reversed_index_));
  }
  float u1_at(uint32_t slot) const {
    if (random_) return at(slot).u1;
    const uint64_t h = hash_combine(key_, slot);
    return sample_u1(h, scrambled_index(h, reversed_index_));
  }

 private:
  uint64_t key_;
  uint32_t index_;
  uint32_t reversed_index_;
  bool random_ = false;
  uint32_t pair_ = 0;
};

}  // namespace bakefarm
