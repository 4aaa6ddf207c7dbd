#include "bake/lights.h"
#include "bake/samplers.h"

#include <gtest/gtest.h>

namespace bakefarm {

TEST(Lights, GradientSkyIrradianceMatchesClosedForm) {
  // E on an upward surface under L(y) = h + (z - h) y: 2 pi (h / 2 + (z - h) / 3).
  SkySpec spec;
  spec.type = SkySpec::Type::kGradient;
  spec.zenith = vec3(0.2f, 0.4f, 0.9f);
  spec.horizon = vec3(0.8f, 0.8f, 0.8f);
  spec.ground = vec3(5.0f);  // never seen by an upward surface
  Sky sky(spec);
  const int n = 1 << 16;
  dvec3 sum(0);
  for (int i = 0; i < n; ++i) {
    Sample2 u = sample_2d(3, 0, i);
    vec3 w = cosine_hemisphere(vec3(0, 1, 0), u.u0, u.u1);
    sum += dvec3(sky.radiance(w)) * static_cast<double>(kPi);  // cos / pdf = pi
  }
  for (int c = 0; c < 3; ++c) {
    double expected = 2 * M_PI * (spec.horizon[c] / 2.0 + (spec.zenith[c] - spec.horizon[c]) / 3.0);
    EXPECT_NEAR(sum[c] / n, expected, 1e-3 * expected);
  }
}

TEST(Lights, SunConeSamplesStayInsideTheDisc) {
  Sun sun;
  sun.direction = glm::normalize(vec3(0.3f, 0.8f, -0.2f));
  sun.angular_radius = 0.01f;
  SunSampler sampler(sun);
  dvec3 mean(0);
  for (int i = 0; i < 1024; ++i) {
    Sample2 u = sample_2d(9, 0, i);
    vec3 d = sampler.sample_direction(u.u0, u.u1);
    EXPECT_GE(glm::dot(d, sun.direction), std::cos(0.01f) - 1e-6f);
    mean += dvec3(d);
  }
  EXPECT_GT(glm::dot(vec3(glm::normalize(mean)), sun.direction), 0.99999f);
}

TEST(Lights, PointAndSpotIrradianceFollowInverseSquare) {
  LightingSpec spec;
  spec.point_lights.push_back({vec3(0, 10, 0), vec3(100)});
  SpotLight spot;
  spot.position = vec3(0, 4, 0);
  spot.direction = vec3(0, -1, 0);
  spot.intensity = vec3(50);
  spot.cos_outer = std::cos(0.5f);
  spot.cos_inner = std::cos(0.3f);
  spec.spot_lights.push_back(spot);
  LocalLights lights(spec);
  LightSample p = lights.evaluate(0, vec3(0, 0, 0));
  EXPECT_NEAR(p.irradiance.x, 1.0f, 1e-6f);
  EXPECT_NEAR(p.distance, 10.0f, 1e-5f);
  LightSample on_axis = lights.evaluate(1, vec3(0, 0, 0));
  EXPECT_NEAR(on_axis.irradiance.x, 50.0f / 16.0f, 1e-5f);
  LightSample outside = lights.evaluate(1, vec3(10, 0, 0));  // far outside the cone
  EXPECT_EQ(outside.irradiance.x, 0.0f);
  // Choosing one light by power and weighting by 1/probability is unbiased.
  dvec3 sum(0);
  const int n = 1 << 20;  // stratified u: the error is one stratum's weight, ~1/n
  for (int i = 0; i < n; ++i) {
    LightSample s;
    float w = 0;
    if (lights.sample(vec3(0), (i + 0.5f) / n, s, w)) sum += dvec3(s.irradiance * w);
  }
  EXPECT_NEAR(sum.x / n, 1.0 + 50.0 / 16.0, 1e-3);
}

}  // namespace bakefarm
