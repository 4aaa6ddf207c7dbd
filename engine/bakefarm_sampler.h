// bakefarm_sampler.h -- the runtime lookup of a bakefarm zone texture, header-only (C++17, GLM).
//
// Copy this file into an engine.  It is the CPU twin of bakefarm_sampler.hlsl / .glsl and of
// scheduler/bakefarm/sampler.py (the one definition of the mapping; docs/texture-format.md):
//
//   u = (x - x0) / (x1 - x0),  v = (z - z0) / (z1 - z0)        row 0 of every level is z0
//   lod = k + (y - h_k) / (h_{k+1} - h_k)  for h_k <= y <= h_{k+1}, clamped to [0, N-1]
//   value = lerp(bilinear(level floor(lod)), bilinear(level floor(lod)+1), fract(lod))
//   bilinear: texel centres at (i + 0.5) / size, clamp to edge
//
// GPU sampler state that gives the same result: min/mag/mip filter LINEAR (trilinear), address
// mode CLAMP (to edge) in u and v, MinLOD = 0, MaxLOD = N - 1, LOD bias 0, no anisotropy;
// sample with an explicit LOD (SampleLevel / textureLod).  The N level heights and the bounds
// are constants the engine gets from the texture's metadata (bakefarm:levels, bakefarm:bounds).
#pragma once

#include <glm/glm.hpp>

#include <algorithm>
#include <cmath>
#include <cstddef>

namespace bakefarm {

constexpr int kMaxLevels = 16;

// What an engine puts in a constant buffer for one zone texture.
struct ZoneMapping {
  float x0 = 0.f, z0 = 0.f, x1 = 1.f, z1 = 1.f;  // bounds (metres)
  int num_levels = 1;                             // N
  float heights[kMaxLevels] = {};                 // h_0 < h_1 < ... < h_{N-1} (metres)
};

// One mip level in CPU memory: size x size texels of `channels` floats, row-major, row 0 at z0.
struct LevelView {
  const float* texels = nullptr;
  int size = 0;
  int channels = 4;
};

inline glm::vec2 zone_uv(const ZoneMapping& m, const glm::vec3& p) {
  return glm::vec2((p.x - m.x0) / (m.x1 - m.x0), (p.z - m.z0) / (m.z1 - m.z0));
}

// Piecewise-linear height -> lod, clamped to [0, N-1].
inline float zone_lod(const ZoneMapping& m, float y) {
  const int n = std::min(std::max(m.num_levels, 1), kMaxLevels);
  if (n == 1 || !(y > m.heights[0])) return 0.f;  // also catches NaN
  for (int k = 0; k + 1 < n; ++k) {
    if (y < m.heights[k + 1]) {
      const float lod = float(k) + (y - m.heights[k]) / (m.heights[k + 1] - m.heights[k]);
      return std::min(std::max(lod, 0.f), float(n - 1));
    }
  }
  return float(n - 1);
}

// Bilinear lookup of one level at (u, v), clamp to edge.  Up to 4 channels are returned.
inline glm::vec4 bilinear(const LevelView& l, const glm::vec2& uv) {
  const float fx = uv.x * float(l.size) - 0.5f;
  const float fy = uv.y * float(l.size) - 0.5f;
  const float flx = std::floor(fx), fly = std::floor(fy);
  const float tx = fx - flx, ty = fy - fly;
  const int last = l.size - 1;
  // clamp in float first: u far outside [0, 1] must not overflow an int
  const int x0 = int(std::min(std::max(flx, -1.f), float(l.size)));
  const int y0 = int(std::min(std::max(fly, -1.f), float(l.size)));
  const int xa = std::min(std::max(x0, 0), last), xb = std::min(std::max(x0 + 1, 0), last);
  const int ya = std::min(std::max(y0, 0), last), yb = std::min(std::max(y0 + 1, 0), last);
  const int nc = std::min(l.channels, 4);
  auto texel = [&](int x, int y) {
    glm::vec4 t(0.f);
    const float* p = l.texels + (std::size_t(y) * std::size_t(l.size) + std::size_t(x)) * std::size_t(l.channels);
    for (int c = 0; c < nc; ++c) t[c] = p[c];
    return t;
  };
  const glm::vec4 top = texel(xa, ya) * (1.f - tx) + texel(xb, ya) * tx;
  const glm::vec4 bot = texel(xa, yb) * (1.f - tx) + texel(xb, yb) * tx;
  return top * (1.f - ty) + bot * ty;
}

// Trilinear lookup at (u, v, lod) over levels[0..num_levels-1].
inline glm::vec4 sample_uvl(const LevelView* levels, int num_levels, const glm::vec2& uv, float lod) {
  const int n = std::max(num_levels, 1);
  lod = std::min(std::max(lod, 0.f), float(n - 1));
  const int l0 = std::min(int(std::floor(lod)), n - 1);
  const int l1 = std::min(l0 + 1, n - 1);
  const float f = lod - float(l0);
  const glm::vec4 a = bilinear(levels[l0], uv);
  if (f <= 0.f || l1 == l0) return a;
  return a * (1.f - f) + bilinear(levels[l1], uv) * f;
}

// The whole lookup: world position (metres, y up) -> value.  `lod_out` receives the lod used.
inline glm::vec4 sample(const ZoneMapping& m, const LevelView* levels, const glm::vec3& p,
                        float* lod_out = nullptr) {
  const float lod = zone_lod(m, p.y);
  if (lod_out) *lod_out = lod;
  return sample_uvl(levels, m.num_levels, zone_uv(m, p), lod);
}

}  // namespace bakefarm
