// bakefarm_sampler.hlsl -- runtime lookup of a bakefarm zone texture (HLSL, SM 5.0+).
// Same mapping as bakefarm_sampler.h / scheduler/bakefarm/sampler.py (docs/texture-format.md).
//
// Sampler state (D3D11_SAMPLER_DESC / D3D12_SAMPLER_DESC):
//   Filter         = D3D11_FILTER_MIN_MAG_MIP_LINEAR      (trilinear, no anisotropy)
//   AddressU/V/W   = D3D11_TEXTURE_ADDRESS_CLAMP          (clamp to edge)
//   MipLODBias     = 0
//   MaxAnisotropy  = 1
//   MinLOD         = 0
//   MaxLOD         = N - 1                                (levels past N-1 are padding)
// The texture: DXGI_FORMAT_R16G16B16A16_FLOAT (irradiance.ktx2) or R16_FLOAT (ao.ktx2),
// every mip level uploaded; row 0 of each level is z0 (no vertical flip).

#ifndef BAKEFARM_MAX_LEVELS
#define BAKEFARM_MAX_LEVELS 16
#endif

cbuffer BakefarmZone : register(b7)
{
    float4 BakefarmBounds;        // x0, z0, 1/(x1-x0), 1/(z1-z0)
    float4 BakefarmHeights[4];    // h_0..h_15, packed 4 a register: h_k = BakefarmHeights[k >> 2][k & 3]
    uint   BakefarmNumLevels;     // N
};

Texture2D<float4> BakefarmIrradiance : register(t7);
SamplerState      BakefarmSampler    : register(s7);

float BakefarmHeight(uint k) { return BakefarmHeights[k >> 2][k & 3]; }

// Piecewise-linear height -> lod, clamped to [0, N-1].
float BakefarmLod(float y)
{
    if (BakefarmNumLevels <= 1 || !(y > BakefarmHeight(0)))
        return 0.0;
    [loop] for (uint k = 0; k + 1 < BakefarmNumLevels; ++k)
    {
        float h0 = BakefarmHeight(k), h1 = BakefarmHeight(k + 1);
        if (y < h1)
            return clamp(float(k) + (y - h0) / (h1 - h0), 0.0, float(BakefarmNumLevels - 1));
    }
    return float(BakefarmNumLevels - 1);
}

float2 BakefarmUV(float3 worldPos)
{
    return (worldPos.xz - BakefarmBounds.xy) * BakefarmBounds.zw;
}

// Average directional irradiance A (W/m^2, linear RGB) at a world position; a diffuse surface
// of albedo a gets ambient radiance a / pi * A.
float3 BakefarmAmbient(float3 worldPos)
{
    return BakefarmIrradiance.SampleLevel(BakefarmSampler, BakefarmUV(worldPos), BakefarmLod(worldPos.y)).rgb;
}
