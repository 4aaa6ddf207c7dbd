// integrators.cpp: the path tracer, AO and height estimators.
#include "bake/integrators.h"

#include "util/check.h"

namespace bakefarm {

namespace {
// The nearest surface along the ray shows its inside: a back face, or a front face with a
// coplanar back face at the same distance (two solids touching there).
bool sees_inside(const Scene& scene, const vec3& p, const vec3& w, const SurfaceHit& hit) {
  if (!hit.hit) return false;
  if (hit.back_face) return true;
  return scene.back_face_near(p, w, hit.t, scene.ray_epsilon(hit.position));
}
}  // namespace

bool starts_inside(const Scene& scene, const vec3& p, const vec3& w, const SurfaceHit& first) {
  return sees_inside(scene, p, w, first) || sees_inside(scene, p, -w, scene.intersect(p, -w));
}

IrradianceIntegrator::IrradianceIntegrator(const Scene& scene, const LightingSpec& lighting, const Sky& sky,
                                           const BakeSettings& settings)
    : scene_(scene), sky_(sky), local_(lighting), settings_(settings), emitters_(scene) {
  if (lighting.sun && max_component(lighting.sun->irradiance) > 0) sun_.emplace(*lighting.sun);
  sample_emitters_ = settings.sample_emitters && !settings.skip_emissive && !emitters_.empty();
  sample_sky_ = settings.sample_emitters && sky.can_sample();
  if (sample_emitters_) {
    // Power over the scene's footprint: the sun's irradiance (at most), the sky's pi x mean radiance.
    const vec3 extent = scene.bounds_max() - scene.bounds_min();
    const double footprint = std::max(1.0, static_cast<double>(extent.x) * extent.z);
    double other = kPi * sky.mean_luminance() * footprint;
    if (sun_) other += luminance(sun_->sun.irradiance) * footprint;
    const double share = emitters_.power() / (emitters_.power() + other);
    emitter_share_ = static_cast<float>(std::clamp(share, static_cast<double>(kMinEmitterShare), 1.0));
  }
}

vec3 IrradianceIntegrator::emitter_light(const vec3& x, const vec3* normal, SampleStream& stream) const {
  auto path_pdf = [normal](const vec3& w) {
    return normal ? std::fmax(glm::dot(*normal, w), 0.0f) * kInvPi : 0.25f * kInvPi;
  };
  vec3 sum(0);
  if (sample_emitters_) {
    Sample2 pick = stream.next_2d();
    // With probability emitter_share_ (pick.u0 below it, rescaled to 0..1 for the choice); the
    // point's numbers are drawn only then (the stream's layout is still a function of the sample).
    if (pick.u0 < emitter_share_) {
      pick.u0 = std::fmin(pick.u0 / emitter_share_, std::nextafter(1.0f, 0.0f));
      Sample2 point = stream.next_2d();
      EmitterDirection e = emitters_.sample(x, pick, point);
      const float pdf_path = path_pdf(e.direction);
      const float pdf_light = emitter_share_ * e.pdf;  // as a strategy of emitter_share_ samples
      if (e.pdf > 0 && pdf_path > 0 && max_component(e.radiance) > 0) {
        const float tmax = e.distance - 2 * scene_.ray_epsilon(x + e.direction * e.distance);
        if (tmax > 0 && !scene_.occluded(x, e.direction, tmax))
          sum += e.radiance * (pdf_path / pdf_light * power_heuristic(pdf_light, pdf_path));
      }
    }
  }
  if (sample_sky_) {
    EmitterDirection e = sky_.sample(stream.next_2d());
    const float pdf_path = path_pdf(e.direction);
    if (e.pdf > 0 && pdf_path > 0 && max_component(e.radiance) > 0 && !scene_.occluded(x, e.direction))
      sum += e.radiance * (pdf_path / e.pdf * power_heuristic(e.pdf, pdf_path));
  }
  return sum;
}

vec3 IrradianceIntegrator::light_at_point(const vec3& p, SampleStream& stream) const {
  // (1/4) L / pdf_light = pi * (L * pdf_path / pdf_light) with pdf_path = 1 / 4 pi.
  return kPi * emitter_light(p, nullptr, stream);
}

vec3 IrradianceIntegrator::incoming(const SurfaceHit& first, const vec3& w, SampleStream& stream, float w_pdf) const {
  vec3 radiance(0), throughput(1);
  SurfaceHit hit = first;
  vec3 direction = w;
  // Whether the previous vertex did next-event estimation of emitters and sky, and the density
  // with which it chose `direction`: what an emitter or the sky hit now is weighted against.
  bool mis = w_pdf > 0;
  float path_pdf = w_pdf;
  for (int vertex = 0;; ++vertex) {
    if (!hit.hit) {
      const float weight = mis && sample_sky_ ? power_heuristic(path_pdf, sky_.pdf(direction)) : 1.0f;
      radiance += throughput * sky_.radiance(direction) * weight;
      break;
    }
    // A path that reaches the inside of a solid (seen through a single-sided surface) ends dark.
    if (hit.back_face) break;
    const Material& m = *hit.material;
    if (!settings_.skip_emissive && max_component(m.emission) > 0) {
      float weight = 1.0f;
      if (mis && sample_emitters_) {
        const float light_pdf =
            emitter_share_ * EmissiveTriangles::to_solid_angle(emitters_.pdf_area(hit.primitive), hit.t,
                                                               -glm::dot(direction, hit.normal));
        weight = power_heuristic(path_pdf, light_pdf);
      }
      radiance += throughput * m.emission * weight;
    }
    if (vertex >= settings_.max_bounces || max_component(m.albedo) <= 0) break;

    const vec3 n = hit.normal;
    const vec3 x = hit.position + n * scene_.ray_epsilon(hit.position);
    const vec3 brdf = m.albedo * kInvPi;
    // Next event: sun (a point sun needs no random numbers).
    if (sun_) {
      Sample2 sun_u = sun_->sun.angular_radius > 0 ? stream.next_2d() : Sample2{0, 0};
      vec3 ws = sun_->sample_direction(sun_u.u0, sun_u.u1);
      float cos_s = glm::dot(n, ws);
      if (cos_s > 0 && !scene_.occluded(x, ws)) radiance += throughput * brdf * sun_->sun.irradiance * cos_s;
    }
    // Next event: one local light, chosen by power.
    Sample2 light_u = stream.next_2d();
    LightSample ls;
    float pick_weight = 0;
    if (!local_.empty() && local_.sample(x, light_u.u0, ls, pick_weight)) {
      float cos_l = glm::dot(n, ls.direction);
      if (cos_l > 0 && !scene_.occluded(x, ls.direction, ls.distance * 0.9999f))
        radiance += throughput * brdf * ls.irradiance * (cos_l * pick_weight);
    }
    // Next event: emissive triangles and an envmap sky, MIS-weighted against the bounce below.
    if (sample_emitters_ || sample_sky_) radiance += throughput * m.albedo * emitter_light(x, &n, stream);
    // Continue along a cosine-weighted direction: BRDF * cos / pdf = albedo.
    Sample2 bounce_u = stream.next_2d();
    direction = cosine_hemisphere(n, bounce_u.u0, bounce_u.u1);
    mis = true;
    path_pdf = std::fmax(glm::dot(n, direction), 0.0f) * kInvPi;
    throughput *= m.albedo;
    if (vertex >= 2) {
      float survive = std::fmin(0.95f, max_component(throughput));
      if (light_u.u1 >= survive) break;
      throughput /= survive;
    }
    hit = scene_.intersect(x, direction);
  }
  return radiance;
}

vec3 IrradianceIntegrator::direct_at_point(const vec3& p, SampleStream& stream) const {
  // A free-space point has no normal: the sun's share of A is E/4 where it is visible.
  vec3 direct(0);
  Sample2 u = stream.next_2d();
  if (sun_) {
    vec3 ws = sun_->sample_direction(u.u0, u.u1);
    if (!scene_.occluded(p, ws)) direct += 0.25f * sun_->sun.irradiance;
  }
  for (size_t i = 0; i < local_.size(); ++i) {
    LightSample ls = local_.evaluate(i, p);
    if (max_component(ls.irradiance) > 0 && !scene_.occluded(p, ls.direction, ls.distance * 0.9999f))
      direct += 0.25f * ls.irradiance;
  }
  return direct;
}

SampleValue IrradianceIntegrator::sample(const vec3& p, SampleStream& stream) const {
  Sample2 u = stream.next_2d();
  vec3 w = uniform_sphere(u.u0, u.u1);
  SurfaceHit first = scene_.intersect(p, w);
  SampleValue out;
  if (starts_inside(scene_, p, w, first)) return out;
  out.valid = true;
  out.value = value(p, w, first, stream);
  return out;
}

vec3 IrradianceIntegrator::value(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream) const {
  vec3 v(0);
  if (sample_emitters_ || sample_sky_) {
    v = light_at_point(p, stream);
    v += kPi * incoming(first, w, stream, 0.25f * kInvPi);
  } else {
    v = kPi * incoming(first, w, stream);
  }
  if (settings_.include_direct) v += direct_at_point(p, stream);
  return v;
}

SampleValue AoIntegrator::sample(const vec3& p, SampleStream& stream) const {
  Sample2 u = stream.next_2d();
  vec3 w = uniform_sphere(u.u0, u.u1);
  // Traced to infinity so that validity is judged exactly as for irradiance.
  SurfaceHit first = scene_.intersect(p, w);
  SampleValue out;
  if (starts_inside(scene_, p, w, first)) return out;
  out.valid = true;
  out.value = vec3(first.hit && first.t < radius_ ? 0.0f : 1.0f);
  return out;
}

SampleValue HeightIntegrator::sample(float x, float z) const {
  SampleValue out;
  if (scene_.empty()) return out;
  float top = scene_.bounds_max().y + 1.0f;
  SurfaceHit hit = scene_.intersect(vec3(x, top, z), vec3(0, -1, 0));
  if (!hit.hit) return out;
  out.valid = true;
  out.value = vec3(top - hit.t);
  return out;
}

}  // namespace bakefarm
