// bakefarm_sampler.glsl -- runtime lookup of a bakefarm zone texture (GLSL 4.50 / Vulkan GLSL).
// Same mapping as bakefarm_sampler.h / scheduler/bakefarm/sampler.py (docs/texture-format.md).
// Include after `#version 450`; define BAKEFARM_SET / BAKEFARM_BINDING to place the resources.
//
// Sampler state:
//   OpenGL: GL_TEXTURE_MIN_FILTER = GL_LINEAR_MIPMAP_LINEAR, GL_TEXTURE_MAG_FILTER = GL_LINEAR,
//           GL_TEXTURE_WRAP_S/T = GL_CLAMP_TO_EDGE, GL_TEXTURE_MIN_LOD = 0,
//           GL_TEXTURE_MAX_LOD = N - 1, GL_TEXTURE_LOD_BIAS = 0,
//           GL_TEXTURE_MAX_ANISOTROPY = 1
//   Vulkan: magFilter = minFilter = VK_FILTER_LINEAR, mipmapMode = VK_SAMPLER_MIPMAP_MODE_LINEAR,
//           addressModeU/V/W = VK_SAMPLER_ADDRESS_MODE_CLAMP_TO_EDGE, mipLodBias = 0,
//           anisotropyEnable = VK_FALSE, minLod = 0, maxLod = N - 1
// The texture: VK_FORMAT_R16G16B16A16_SFLOAT / GL_RGBA16F (irradiance.ktx2), every mip level
// uploaded; row 0 of each level is z0 (upload rows in file order, no vertical flip).

#ifndef BAKEFARM_SET
#define BAKEFARM_SET 0
#endif
#ifndef BAKEFARM_BINDING
#define BAKEFARM_BINDING 7
#endif

layout(std140, set = BAKEFARM_SET, binding = BAKEFARM_BINDING) uniform BakefarmZone {
    vec4 bakefarmBounds;      // x0, z0, 1/(x1-x0), 1/(z1-z0)
    vec4 bakefarmHeights[4];  // h_0..h_15: h_k = bakefarmHeights[k >> 2][k & 3]
    uint bakefarmNumLevels;   // N
};
layout(set = BAKEFARM_SET, binding = BAKEFARM_BINDING + 1) uniform sampler2D bakefarmIrradiance;

float bakefarmHeight(uint k) { return bakefarmHeights[k >> 2u][k & 3u]; }

// Piecewise-linear height -> lod, clamped to [0, N-1].
float bakefarmLod(float y) {
    if (bakefarmNumLevels <= 1u || !(y > bakefarmHeight(0u))) return 0.0;
    for (uint k = 0u; k + 1u < bakefarmNumLevels; ++k) {
        float h0 = bakefarmHeight(k), h1 = bakefarmHeight(k + 1u);
        if (y < h1) return clamp(float(k) + (y - h0) / (h1 - h0), 0.0, float(bakefarmNumLevels - 1u));
    }
    return float(bakefarmNumLevels - 1u);
}

vec2 bakefarmUV(vec3 worldPos) { return (worldPos.xz - bakefarmBounds.xy) * bakefarmBounds.zw; }

// Average directional irradiance A (W/m^2, linear RGB); diffuse ambient radiance = albedo / pi * A.
vec3 bakefarmAmbient(vec3 worldPos) {
    return textureLod(bakefarmIrradiance, bakefarmUV(worldPos), bakefarmLod(worldPos.y)).rgb;
}
