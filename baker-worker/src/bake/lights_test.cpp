#include "bake/lights.h"
#include "bake/samplers.h"
#include "util/scratch_dir.h"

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

#include "bake/test_scenes.h"

#include <OpenImageIO/imageio.h>

#include <filesystem>
#include <memory>

namespace bakefarm {
namespace {

// Irradiance at the origin (normal +y) from a uniformly emitting rectangle [x0,x1] x [z0,z1] in
// the plane y = h, facing down (Howell's catalogue, point to parallel rectangle, by corners).
double rectangle_irradiance(double radiance, double x0, double x1, double z0, double z1, double h) {
  auto corner = [h](double a, double b) {  // odd in a and in b
    double ra = std::sqrt(a * a + h * h), rb = std::sqrt(b * b + h * h);
    return 0.5 * (a / ra * std::atan(b / ra) + b / rb * std::atan(a / rb));
  };
  return radiance * (corner(x1, z1) - corner(x0, z1) - corner(x1, z0) + corner(x0, z0));
}

void add_ceiling_quad(Scene& scene, float x0, float x1, float z0, float z1, float y, const Material& m) {
  std::vector<vec3> p = {{x0, y, z0}, {x1, y, z0}, {x1, y, z1}, {x0, y, z1}};
  scene.add_mesh(p, {0, 1, 2, 0, 2, 3}, m, "emitter");  // front face down
}

}  // namespace

TEST(Lights, EmissiveRectanglesIrradianceMatchesClosedForm) {
  // Two emitting rectangles above a point, of different size and radiance, and a grey floor that
  // does not emit: power-weighted choice + a uniform point on the triangle, weighted by 1/pdf.
  Scene scene;
  Material bright, dim, floor;
  bright.emission = vec3(40, 20, 10);
  dim.emission = vec3(2);
  add_ceiling_quad(scene, -0.5f, 0.5f, -0.5f, 0.5f, 3.0f, bright);
  add_ceiling_quad(scene, 1.0f, 5.0f, -2.0f, 1.0f, 2.0f, dim);
  testing::add_ground(scene, 10, 0, floor);
  scene.commit();
  EmissiveTriangles emitters(scene);
  ASSERT_EQ(emitters.size(), 4u);
  double total_probability = 0;
  for (uint32_t t = 0; t < scene.triangle_count(); ++t) {
    vec3 a, b, c;
    scene.triangle(t, a, b, c);
    total_probability += emitters.pdf_area(t) * 0.5 * glm::length(glm::cross(b - a, c - a));
    if (max_component(scene.material(t).emission) <= 0) {
      EXPECT_EQ(emitters.pdf_area(t), 0.0f);
    }
  }
  EXPECT_NEAR(total_probability, 1.0, 1e-5);
  const int n = 1 << 16;
  dvec3 sum(0);
  for (int i = 0; i < n; ++i) {
    EmitterDirection e = emitters.sample(vec3(0), sample_2d(11, 0, i), sample_2d(11, 1, i));
    if (e.pdf > 0) sum += dvec3(e.radiance) * static_cast<double>(std::fmax(e.direction.y, 0.0f) / e.pdf);
  }
  for (int c = 0; c < 3; ++c) {
    double expected = rectangle_irradiance(bright.emission[c], -0.5, 0.5, -0.5, 0.5, 3.0) +
                      rectangle_irradiance(dim.emission[c], 1.0, 5.0, -2.0, 1.0, 2.0);
    EXPECT_NEAR(sum[c] / n, expected, 2e-3 * expected) << "channel " << c;
  }
}

TEST(Lights, EmitterSeenFromBehindGivesNothing) {
  Scene scene;
  Material m;
  m.emission = vec3(5);
  add_ceiling_quad(scene, -1, 1, -1, 1, 2.0f, m);
  scene.commit();
  EmissiveTriangles emitters(scene);
  for (int i = 0; i < 64; ++i) {
    EmitterDirection e = emitters.sample(vec3(0, 4, 0), sample_2d(3, 0, i), sample_2d(3, 1, i));
    EXPECT_EQ(e.pdf, 0.0f);
    EXPECT_EQ(max_component(e.radiance), 0.0f);
  }
}

namespace {

// A lat-long EXR: a dim blue-to-orange gradient and a small bright "sun" 30 degrees up in the east.
std::string write_sky_exr(const std::string& name, int width, int height) {
  namespace fs = std::filesystem;
  static const fs::path dir = scratch_dir("lights");
  std::string path = (dir / name).string();
  std::vector<float> pixels(static_cast<size_t>(width) * height * 3);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      float t = (y + 0.5f) / height;
      float* p = &pixels[(static_cast<size_t>(y) * width + x) * 3];
      p[0] = 0.2f + 0.8f * t;
      p[1] = 0.3f + 0.3f * t;
      p[2] = 1.0f - 0.7f * t;
      // Sun: u = 1/4 (east), polar angle 60 degrees (v = 1/3): 2 x 2 texels.
      int sx = width / 4, sy = height / 3;
      if ((x == sx || x == sx - 1) && (y == sy || y == sy - 1)) p[0] = p[1] = p[2] = 5000.0f;
    }
  auto out = OIIO::ImageOutput::create(path);
  OIIO::ImageSpec spec(width, height, 3, OIIO::TypeDesc::FLOAT);
  EXPECT_TRUE(out && out->open(path, spec) && out->write_image(OIIO::TypeDesc::FLOAT, pixels.data()) && out->close());
  return path;
}

// Midpoint quadrature of f(direction) over the polar angles [0, theta_max] and all azimuths.
template <class F>
double quadrature(F f, double theta_max, int n_theta, int n_phi) {
  double sum = 0;
  for (int i = 0; i < n_theta; ++i) {
    double theta = (i + 0.5) * theta_max / n_theta;
    for (int j = 0; j < n_phi; ++j) {
      double phi = (j + 0.5) * 2 * M_PI / n_phi;
      vec3 d(static_cast<float>(std::sin(theta) * std::sin(phi)), static_cast<float>(std::cos(theta)),
             static_cast<float>(-std::sin(theta) * std::cos(phi)));
      sum += f(d) * std::sin(theta);
    }
  }
  return sum * (theta_max / n_theta * 2 * M_PI / n_phi);
}

}  // namespace

TEST(Lights, EnvmapImportanceSamplingIsUnbiasedAndFarLessNoisy) {
  SkySpec spec;
  spec.type = SkySpec::Type::kEnvmap;
  spec.envmap_path = write_sky_exr("sun.exr", 128, 64);
  spec.envmap_rotation = 0.3f;
  Sky sky(spec);
  ASSERT_TRUE(sky.can_sample());
  // Irradiance on an upward surface, and the density's integral over the sphere.
  const double lum = quadrature([&](const vec3& d) { return luminance(sky.radiance(d)) * d.y; }, M_PI / 2, 2048, 4096);
  const double pdf_integral = quadrature([&](const vec3& d) { return sky.pdf(d); }, M_PI, 2048, 2048);
  const vec3 up(0, 1, 0);
  const int n = 1 << 14;
  double is_sum = 0, is_sq = 0, cos_sum = 0, cos_sq = 0;
  for (int i = 0; i < n; ++i) {
    EmitterDirection e = sky.sample(sample_2d(5, 0, i));
    ASSERT_GT(e.pdf, 0.0f);
    // The density of a sampled direction is the one pdf() gives it (what MIS weights use).
    EXPECT_NEAR(sky.pdf(e.direction), e.pdf, 2e-3f * e.pdf);
    double v = luminance(e.radiance) * std::fmax(glm::dot(up, e.direction), 0.0f) / e.pdf;
    is_sum += v;
    is_sq += v * v;
    Sample2 u = sample_2d(6, 0, i);
    vec3 w = cosine_hemisphere(up, u.u0, u.u1);
    double c = luminance(sky.radiance(w)) * M_PI;
    cos_sum += c;
    cos_sq += c * c;
  }
  const double is_mean = is_sum / n, cos_mean = cos_sum / n;
  const double is_var = is_sq / n - is_mean * is_mean, cos_var = cos_sq / n - cos_mean * cos_mean;
  std::printf("envmap irradiance %.4f: importance sampled %.4f (sd %.3f), cosine %.4f (sd %.3f)\n", lum, is_mean,
              std::sqrt(is_var), cos_mean, std::sqrt(cos_var));
  EXPECT_NEAR(is_mean, lum, 3e-3 * lum);
  EXPECT_NEAR(pdf_integral, 1.0, 1e-2);
  EXPECT_LT(is_var, 0.01 * cos_var);  // the sun texels dominate: cosine samples rarely find them
}

TEST(Lights, AnalyticSkiesAreNotSampled) {
  SkySpec spec;
  spec.type = SkySpec::Type::kGradient;
  spec.zenith = vec3(1);
  Sky sky(spec);
  EXPECT_FALSE(sky.can_sample());
  EXPECT_EQ(sky.pdf(vec3(0, 1, 0)), 0.0f);
}

}  // namespace bakefarm
