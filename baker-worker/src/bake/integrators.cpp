// integrators.cpp: the path tracer, AO and height estimators (the light connections: light_connections.cpp).
#include "bake/integrators.h"

#include "bake/light_pick.h"
#include "bake/path_densities.h"
#include "util/check.h"

namespace bakefarm {

using paths::first_segment_area_pdf;
using paths::sees_inside;
using paths::three_way;

namespace {
// The light connections' stream (SampleStream::derived).
constexpr uint64_t kConnectionStream = 0xc0111ec7u;
}  // namespace

bool starts_inside(const Scene& scene, const vec3& p, const vec3& w, const SurfaceHit& first) {
  return sees_inside(scene, p, w, first) || sees_inside(scene, p, -w, scene.intersect(p, -w));
}

TimeLights::TimeLights(const Scene& scene, const LightingSpec& lighting, const Sky& sky_, const BakeSettings& settings,
                       bool sample_emitters, double emitter_power)
    : sky(sky_), local(lighting) {
  if (lighting.sun && max_component(lighting.sun->irradiance) > 0) sun.emplace(*lighting.sun);
  sample_sky = settings.sample_emitters && sky.can_sample();
  if (sample_emitters) {
    // Power over the scene's footprint: the sun's irradiance (at most), the sky's pi x mean radiance.
    const vec3 extent = scene.bounds_max() - scene.bounds_min();
    const double footprint = std::max(1.0, static_cast<double>(extent.x) * extent.z);
    double other = kPi * sky.mean_luminance() * footprint;
    if (sun) other += luminance(sun->sun.irradiance) * footprint;
    const double share = emitter_power / (emitter_power + other);
    emitter_share =
        static_cast<float>(std::clamp(share, static_cast<double>(IrradianceIntegrator::kMinEmitterShare), 1.0));
  }
}

IrradianceIntegrator::IrradianceIntegrator(const Scene& scene, const LightingSpec& lighting, const Sky& sky,
                                           const BakeSettings& settings)
    : IrradianceIntegrator(scene, std::vector<const LightingSpec*>{&lighting}, std::vector<const Sky*>{&sky},
                           settings) {}

IrradianceIntegrator::IrradianceIntegrator(const Scene& scene, const std::vector<const LightingSpec*>& lightings,
                                           const std::vector<const Sky*>& skies, const BakeSettings& settings)
    : scene_(scene), settings_(settings), emitters_(scene) {
  CHECK(!lightings.empty() && lightings.size() == skies.size() && lightings.size() <= kMaxTimesOfDay);
  sample_emitters_ = settings.sample_emitters && !settings.skip_emissive && !emitters_.empty();
  times_.reserve(lightings.size());
  for (size_t t = 0; t < lightings.size(); ++t)
    times_.emplace_back(scene, *lightings[t], *skies[t], settings, sample_emitters_, emitters_.power());
  // The guided and cache estimators make their first segments otherwise (the connections' MIS
  // weights are the uniform direction's): for them the setting does nothing.
  if (settings.light_connections && settings.estimator == "path" && settings.max_bounces >= 1) {
    for (const TimeLights& T : times_) connect_local_ |= !T.local.empty();
    connect_emitters_ = sample_emitters_;
    // The path makes p -> x0 ... x(k-1) -> y -> light only with k + 1 bounces.
    if (connects_lights()) connected_vertices_ = std::min(settings.connected_vertices, settings.max_bounces - 1);
  }
}

IrradianceIntegrator::EmitterNumbers IrradianceIntegrator::emitter_numbers(SampleStream& stream,
                                                                           TimeMask active) const {
  // Three slots whatever the lighting; a pair no active time uses is skipped, not computed.
  bool sky = false;
  for_each_time(active, [&](size_t t) { sky |= times_[t].sample_sky; });
  EmitterNumbers u{};
  u.stream = &stream;
  u.pick_slot = stream.reserve();
  u.choose = sample_emitters_ ? stream.u0_at(u.pick_slot) : 0.0f;
  u.point_slot = stream.reserve();
  u.sky = sky ? stream.next_2d() : stream.skip();
  return u;
}

float IrradianceIntegrator::emitter_pdf_area(uint32_t primitive, const vec3& from) const {
  return settings_.emitters_by_contribution ? emitters_.pdf_area_near(primitive, from) : emitters_.pdf_area(primitive);
}

vec3 IrradianceIntegrator::emitter_part(float share, const vec3& x, const vec3* normal, const EmitterNumbers& u,
                                        const FirstVertex* first, float connected) const {
  vec3 sum(0);
  if (!sample_emitters_) return sum;
  // With probability `share` (pick.u0 below it, rescaled to 0..1 for the choice).
  if (!(u.choose < share)) return sum;
  Sample2 pick = u.pick();
  pick.u0 = min_of(pick.u0 / share, std::nextafter(1.0f, 0.0f));
  EmitterDirection e = settings_.emitters_by_contribution ? emitters_.sample_near(x, pick, u.point())
                                                          : emitters_.sample(x, pick, u.point());
  const float pdf_path = normal ? max_of(glm::dot(*normal, e.direction), 0.0f) * kInvPi : 0.25f * kInvPi;
  const float pdf_light = share * e.pdf;  // as a strategy of `share` samples
  if (e.pdf > 0 && pdf_path > 0 && max_component(e.radiance) > 0) {
    const float tmax = e.distance - 2 * scene_.ray_epsilon(x + e.direction * e.distance);
    if (tmax > 0 && !scene_.occluded(x, e.direction, tmax) && (normal || kept_at_point(x, e.direction))) {
      float weight = power_heuristic(pdf_light, pdf_path);
      if (first) {
        // The connection's density of this path, per steradian at x as the other two.
        const double theirs = static_cast<double>(share) * connected * emitter_pdf_area(e.primitive, first->p) *
                              pdf_path * first->inverse_pdf;
        weight = three_way(pdf_light, pdf_path, theirs);
      }
      sum += e.radiance * (pdf_path / pdf_light * weight);
    }
  }
  return sum;
}

vec3 IrradianceIntegrator::sky_part(size_t t, const vec3& x, const vec3* normal, const EmitterNumbers& u) const {
  const TimeLights& T = times_[t];
  if (!T.sample_sky) return vec3(0);
  EmitterDirection e = T.sky.sample(u.sky);
  const float pdf_path = normal ? max_of(glm::dot(*normal, e.direction), 0.0f) * kInvPi : 0.25f * kInvPi;
  if (e.pdf > 0 && pdf_path > 0 && max_component(e.radiance) > 0 && !scene_.occluded(x, e.direction) &&
      (normal || kept_at_point(x, e.direction)))
    return e.radiance * (pdf_path / e.pdf * power_heuristic(e.pdf, pdf_path));
  return vec3(0);
}

bool IrradianceIntegrator::kept_at_point(const vec3& p, const vec3& d) const {
  // Along d the first hit is the emitter's front face or nothing: w_only keeps it.
  return settings_.validity == ValidityRule::kWOnly || !sees_inside(scene_, p, -d, scene_.intersect(p, -d));
}

vec3 IrradianceIntegrator::emitter_light(size_t t, const vec3& x, const vec3* normal, const EmitterNumbers& u) const {
  vec3 sum = emitter_part(times_[t].emitter_share, x, normal, u);
  if (times_[t].sample_sky) sum += sky_part(t, x, normal, u);
  return sum;
}

void IrradianceIntegrator::incoming(const SurfaceHit& first, const vec3& w, SampleStream& stream, float w_pdf,
                                    TimeMask active, vec3* out, const vec3* origin,
                                    const LightVertices* vertices) const {
  for_each_time(active, [&](size_t t) { out[t] = vec3(0); });
  vec3 throughput(1);
  SurfaceHit hit = first;
  vec3 direction = w;
  // Whether the previous vertex did next-event estimation of emitters and sky, and the density
  // with which it chose `direction`: what an emitter or the sky hit now is weighted against.
  bool mis = w_pdf > 0;
  float path_pdf = w_pdf;
  // The point the segment left (the emitters' choice by distance depends on it).
  vec3 from = origin ? *origin : first.position - w * first.t;
  // With emitter connections: the frame of the vertex a connection reaches (set at vertex 0, and
  // at each vertex 1 .. connected_vertices_; used at that vertex's next event and at the next
  // vertex's chance hit).
  FirstVertex first_vertex;
  int frame_vertex = -1;
  const bool emitter_mis = connect_emitters_ && origin;
  // Whether the path's vertices 0 .. connected_vertices_ - 1 connect to the light's point (and so
  // vertices 1 .. connected_vertices_ are also such connections' points).
  const bool path_connected = connected_vertices_ > 0 && origin && vertices;
  bool area_sun = false, local = false;
  for_each_time(active, [&](size_t t) {
    area_sun |= times_[t].sun && times_[t].sun->sun.angular_radius > 0;
    local |= !times_[t].local.empty();
  });
  for (int vertex = 0;; ++vertex) {
    if (!hit.hit) {
      for_each_time(active, [&](size_t t) {
        const TimeLights& T = times_[t];
        const float weight = mis && T.sample_sky ? power_heuristic(path_pdf, T.sky.pdf(direction)) : 1.0f;
        out[t] += throughput * T.sky.radiance(direction) * weight;
      });
      break;
    }
    // An open shell's inside (a back face reached from free space) reflects like its outside:
    // proxy walls have two sides. Closed solids are never entered, so they see no change.
    const Material& m = *hit.material;
    if (!hit.back_face && !settings_.skip_emissive && max_component(m.emission) > 0) {
      const float area_pdf = mis && sample_emitters_ ? emitter_pdf_area(hit.primitive, from) : 0.0f;
      // The emitter connection's choice of this emitter point from p (emitter_connection).
      const bool connected = emitter_mis && frame_vertex >= 0 && frame_vertex == vertex - 1 && mis && sample_emitters_;
      const float connection_area_pdf = connected ? emitter_pdf_area(hit.primitive, first_vertex.p) : 0.0f;
      for_each_time(active, [&](size_t t) {
        float weight = 1.0f;
        if (mis && sample_emitters_) {
          const float share = times_[t].emitter_share;
          const float light_pdf =
              share * EmissiveTriangles::to_solid_angle(area_pdf, hit.t, -glm::dot(direction, hit.normal));
          weight = power_heuristic(path_pdf, light_pdf);
          if (connected) {
            const double theirs = static_cast<double>(share) * (1 - local_connection_share(t)) * connection_area_pdf *
                                  path_pdf * first_vertex.inverse_pdf;
            weight = three_way(path_pdf, light_pdf, theirs);
          }
        }
        out[t] += throughput * m.emission * weight;
      });
    }
    if (vertex >= settings_.max_bounces || max_component(m.albedo) <= 0) break;

    const vec3 n = hit.back_face ? -hit.normal : hit.normal;
    const vec3 x = hit.position + n * scene_.ray_epsilon(hit.position);
    const vec3 brdf = m.albedo * kInvPi;
    // A later vertex is a connection's point only on its front face.
    const bool connection_point = path_connected && vertex >= 1 && vertex <= connected_vertices_ && !hit.back_face;
    // Whether a light connection reaches this vertex (to p at vertex 0, to the vertex before).
    const bool connection_reaches = origin && (vertex == 0 || connection_point);
    if (emitter_mis && connection_reaches) {
      // 1 / the density per unit area of this vertex from the last (at vertex 0 path_pdf is the
      // uniform 1 / 4 pi: 1 / first_segment_area_pdf).
      first_vertex = {*origin, hit.t * hit.t / (path_pdf * -glm::dot(direction, n))};
      frame_vertex = vertex;
    }
    const FirstVertex* frame = emitter_mis && frame_vertex == vertex ? &first_vertex : nullptr;
    // The vertex's six slots, in a fixed order (see the class comment).
    const Sample2 sun_u = area_sun ? stream.next_2d() : stream.skip();
    // u0: which local light; u1: Russian roulette (from the third vertex): drawn only when used.
    const uint32_t light_slot = stream.reserve();
    Sample2 light_u{0, 0};
    if (local) light_u = stream.at(light_slot);
    else if (vertex >= 2) light_u.u1 = stream.u1_at(light_slot);
    const EmitterNumbers emitter_u = emitter_numbers(stream, active);
    // Emitters' next event depends on the time only through its share: times of equal share
    // (nights, most often) share the shadow ray.
    float shares[kMaxTimesOfDay], connected_shares[kMaxTimesOfDay];
    vec3 parts[kMaxTimesOfDay];
    int known = 0;
    for_each_time(active, [&](size_t t) {
      const TimeLights& T = times_[t];
      // Next event: sun.
      if (T.sun) {
        vec3 ws = T.sun->sample_direction(sun_u.u0, sun_u.u1);
        float cos_s = glm::dot(n, ws);
        if (cos_s > 0 && !scene_.occluded(x, ws)) out[t] += throughput * brdf * T.sun->sun.irradiance * cos_s;
      }
      // Next event: one local light, chosen by power (or by its contribution here, light_pick.h).
      LightSample ls;
      float pick_weight = 0;
      size_t light = 0;
      if (!T.local.empty() && (settings_.lights_by_contribution
                                   ? pick_light_by_contribution(T.local, x, n, light_u.u0, ls, pick_weight, &light)
                                   : T.local.sample(x, light_u.u0, ls, pick_weight, &light))) {
        float cos_l = glm::dot(n, ls.direction);
        if (cos_l > 0 && !scene_.occluded(x, ls.direction, ls.distance * 0.9999f)) {
          float weight = cos_l * pick_weight;
          if (connect_local_ && connection_reaches) {
            // p -> y -> light is also a light connection's path (connection()), and p -> x0 ..
            // -> y -> light a connection's to the vertex before (vertex_connection()).
            const float cos_p = -glm::dot(direction, n);
            const float mine = path_pdf * cos_p / (hit.t * hit.t) / pick_weight;
            const float theirs = local_connection_share(t) * connection_probability(T.local, *origin, light) *
                                 T.local.emission_pdf(light, -ls.direction) * cos_l / (ls.distance * ls.distance);
            weight *= power_heuristic(mine, theirs);
          }
          out[t] += throughput * brdf * ls.irradiance * weight;
        }
      }
      // Next event: emissive triangles and an envmap sky, MIS-weighted against the bounce below.
      if (sample_emitters_ || T.sample_sky) {
        vec3 sum(0);
        if (sample_emitters_) {
          // With emitter connections the weight also depends on the time's share of them.
          const float connected = frame ? 1 - local_connection_share(t) : 0.0f;
          int k = 0;
          while (k < known && (shares[k] != T.emitter_share || connected_shares[k] != connected)) ++k;
          if (k == known) {
            shares[k] = T.emitter_share;
            connected_shares[k] = connected;
            parts[k] = emitter_part(T.emitter_share, x, &n, emitter_u, frame, connected);
            ++known;
          }
          sum = parts[k];
        }
        if (T.sample_sky) sum += sky_part(t, x, &n, emitter_u);
        out[t] += throughput * m.albedo * sum;
      }
      if (path_connected && vertex < connected_vertices_)
        out[t] += throughput * vertex_connection(t, x, n, brdf, *vertices);
    });
    // Continue along a cosine-weighted direction: BRDF * cos / pdf = albedo.
    Sample2 bounce_u = stream.next_2d();
    direction = cosine_hemisphere(n, bounce_u.u0, bounce_u.u1);
    mis = true;
    path_pdf = max_of(glm::dot(n, direction), 0.0f) * kInvPi;
    throughput *= m.albedo;
    if (vertex >= 2) {
      float survive = min_of(0.95f, max_component(throughput));
      if (light_u.u1 >= survive) break;
      throughput /= survive;
    }
    hit = scene_.intersect(x, direction);
    from = x;
  }
}

vec3 IrradianceIntegrator::incoming(const SurfaceHit& first, const vec3& w, SampleStream& stream, float w_pdf) const {
  vec3 out[kMaxTimesOfDay];
  incoming(first, w, stream, w_pdf, 1, out);
  return out[0];
}

vec3 IrradianceIntegrator::light_at_point(const vec3& p, SampleStream& stream) const {
  vec3 out[kMaxTimesOfDay];
  light_at_point(p, stream, 1, out);
  return out[0];
}

void IrradianceIntegrator::light_at_point(const vec3& p, SampleStream& stream, TimeMask active, vec3* out) const {
  light_at_point(p, stream, active, out, nullptr);
}

void IrradianceIntegrator::light_at_point(const vec3& p, SampleStream& stream, TimeMask active, vec3* out,
                                          LightVertices* vertices) const {
  // (1/4) L / pdf_light = pi * (L * pdf_path / pdf_light) with pdf_path = 1 / 4 pi.
  const EmitterNumbers u = emitter_numbers(stream, active);
  for_each_time(active, [&](size_t t) { out[t] = kPi * emitter_light(t, p, nullptr, u); });
  if (!connects_lights()) return;
  // Slot 2 of the connections' stream: which kind (u0, against the time's
  // local_connection_share) and, for an emitter's, whether (u1, against its emitter_share).
  const SampleStream numbers = stream.derived(kConnectionStream);
  const Sample2 choose = numbers.at(2);
  if (vertices) vertices->choose = choose;
  if (connect_local_)
    for_each_time(active, [&](size_t t) {
      if (choose.u0 < local_connection_share(t)) out[t] += connection(t, p, numbers, vertices);
    });
  if (connect_emitters_) emitter_connection(p, numbers, choose, active, out, vertices);
}

bool IrradianceIntegrator::samples_at_point() const {
  if (connects_lights()) return true;
  bool sky = false;
  for (const TimeLights& T : times_) sky |= T.sample_sky;
  return sample_emitters_ || sky;
}

vec3 IrradianceIntegrator::direct_at_point(size_t t, const vec3& p, Sample2 u) const {
  // A free-space point has no normal: the sun's share of A is E/4 where it is visible.
  const TimeLights& T = times_[t];
  vec3 direct(0);
  if (T.sun) {
    vec3 ws = T.sun->sample_direction(u.u0, u.u1);
    if (!scene_.occluded(p, ws)) direct += 0.25f * T.sun->sun.irradiance;
  }
  for (size_t i = 0; i < T.local.size(); ++i) {
    LightSample ls = T.local.evaluate(i, p);
    if (max_component(ls.irradiance) > 0 && !scene_.occluded(p, ls.direction, ls.distance * 0.9999f))
      direct += 0.25f * ls.irradiance;
  }
  return direct;
}

vec3 IrradianceIntegrator::direct_at_point(const vec3& p, SampleStream& stream) const {
  return direct_at_point(0, p, stream.next_2d());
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

void IrradianceIntegrator::values(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream,
                                  TimeMask active, vec3* out) const {
  // The point's next event of emitters and sky (three slots), then the path, then the direct
  // term's pair: the order every time sees.
  vec3 light[kMaxTimesOfDay];
  if (connected_vertices_ > 0) {
    LightVertices vertices;
    light_at_point(p, stream, active, light, &vertices);
    incoming(first, w, stream, 0.25f * kInvPi, active, out, &p, &vertices);
  } else {
    light_at_point(p, stream, active, light);
    incoming(first, w, stream, 0.25f * kInvPi, active, out, &p);
  }
  for_each_time(active, [&](size_t t) { out[t] = light[t] + kPi * out[t]; });
  if (settings_.include_direct) {
    const Sample2 u = stream.next_2d();
    for_each_time(active, [&](size_t t) { out[t] += direct_at_point(t, p, u); });
  }
}

vec3 IrradianceIntegrator::value(const vec3& p, const vec3& w, const SurfaceHit& first, SampleStream& stream) const {
  vec3 out[kMaxTimesOfDay];
  values(p, w, first, stream, 1, out);
  return out[0];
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
