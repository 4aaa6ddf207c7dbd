// light_connections.cpp: the light connections of the path tracer (integrators.h): a light's
// first surface point connected to p and to the path's first surface points, and their MIS
// densities.
#include "bake/integrators.h"
#include "bake/light_pick.h"
#include "bake/path_densities.h"

namespace bakefarm {

using paths::first_segment_area_pdf;
using paths::sees_inside;
using paths::three_way;

float IrradianceIntegrator::local_connection_share(size_t t) const {
  if (!connect_local_ || times_[t].local.empty()) return 0.0f;
  return connect_emitters_ ? 0.5f : 1.0f;
}

bool IrradianceIntegrator::sees_first(const vec3& p, const SurfaceHit& y, float& distance, float& cos_p) const {
  const vec3 to_p = p - y.position;
  distance = glm::length(to_p);
  cos_p = glm::dot(y.normal, to_p) / distance;
  if (!(cos_p > 0)) return false;
  const vec3 w = -to_p / distance;
  const SurfaceHit seen = scene_.intersect(p, w);
  return seen.hit && seen.primitive == y.primitive && !sees_inside(scene_, p, w, seen) && kept_at_point(p, w);
}

bool IrradianceIntegrator::connects_emitter(size_t t, Sample2 choose) const {
  return !(choose.u0 < local_connection_share(t)) && choose.u1 < times_[t].emitter_share;
}

void IrradianceIntegrator::emitter_connection(const vec3& p, const SampleStream& numbers, Sample2 choose,
                                              TimeMask active, vec3* out, LightVertices* vertices) const {
  // Slots 3-5 of the connections' stream: the pick, the point, the direction.
  auto connects = [&](size_t t) { return connects_emitter(t, choose); };
  bool any = false;
  for_each_time(active, [&](size_t t) { any |= connects(t); });
  if (!any) return;
  const EmissiveTriangles::EmitterPoint e =
      emitters_.point(p, numbers.at(3), numbers.at(4), settings_.emitters_by_contribution);
  if (!(e.pdf_area > 0) || !(max_component(e.radiance) > 0)) return;
  const Sample2 d = numbers.at(5);
  const vec3 start = e.position + e.normal * scene_.ray_epsilon(e.position);
  const vec3 dir = cosine_hemisphere(e.normal, d.u0, d.u1);
  const SurfaceHit y = scene_.intersect(start, dir);
  if (!y.hit || y.back_face || max_component(y.material->albedo) <= 0) return;
  // Densities: the connection's per unit area at the emitter point and at y; the path's at y
  // (uniform first direction), then at the emitter point by the next event from y or y's bounce.
  const float cos_e = glm::dot(e.normal, dir), cos_y = -glm::dot(y.normal, dir), r2 = y.t * y.t;
  const vec3 x = y.position + y.normal * scene_.ray_epsilon(y.position);
  const float y_by_connection = cos_e * kInvPi * cos_y / r2;
  const float e_by_bounce = cos_y * kInvPi * cos_e / r2;
  const float e_from_y = emitter_pdf_area(e.primitive, x);
  if (vertices) {
    vertices->has_emitter = true;
    vertices->emitter = {
        y.position,  y.normal,   y.material->albedo * e.radiance / e.pdf_area, e.pdf_area * y_by_connection, e_from_y,
        e_by_bounce, e.primitive};
  }
  float distance = 0, cos_p = 0;
  if (!sees_first(p, y, distance, cos_p)) return;
  const float y_by_path = first_segment_area_pdf(cos_p, distance);
  for_each_time(active, [&](size_t t) {
    if (!connects(t)) return;
    const float share = times_[t].emitter_share * (1 - local_connection_share(t));
    const double mine = static_cast<double>(share) * e.pdf_area * y_by_connection;
    const double by_event = static_cast<double>(y_by_path) * times_[t].emitter_share * e_from_y;
    const double by_bounce = static_cast<double>(y_by_path) * e_by_bounce;
    const float weight = three_way(mine, by_event, by_bounce);
    // (1/4) f / pdf = (1/4) albedo L_e cos_p / (distance^2 share pdf_area) (integrators.h).
    out[t] += 0.25f * y.material->albedo * e.radiance * (cos_p / (distance * distance) / (share * e.pdf_area) * weight);
  });
}

namespace {
float connection_weight(const LocalLights& lights, const vec3& p, size_t index) {
  const vec3 d = lights.position(index) - p;
  return lights.power(index) / max_of(glm::dot(d, d), 1.0f);
}
}  // namespace

float IrradianceIntegrator::connection_probability(const LocalLights& lights, const vec3& p, size_t index) const {
  float total = 0;
  for (size_t i = 0; i < lights.size(); ++i) total += connection_weight(lights, p, i);
  return total > 0 ? connection_weight(lights, p, index) / total : 0.0f;
}

float IrradianceIntegrator::path_area_pdf(const LocalLights& lights, const vec3& x, const vec3& n, size_t index,
                                          float cos_p, float to_p) const {
  const float pick = settings_.lights_by_contribution ? light_probability_by_contribution(lights, x, n, index)
                                                      : lights.pick_probability(index);
  return first_segment_area_pdf(cos_p, to_p) * pick;
}

vec3 IrradianceIntegrator::connection(size_t t, const vec3& p, const SampleStream& numbers,
                                      LightVertices* vertices) const {
  const LocalLights& lights = times_[t].local;
  // The light: the running sum of the weights first past u x total (two passes of the same sums,
  // as connection_probability adds them).
  const float u = numbers.u0_at(0);
  float total = 0;
  for (size_t i = 0; i < lights.size(); ++i) total += connection_weight(lights, p, i);
  if (!(total > 0)) return vec3(0);
  size_t light = lights.size() - 1;
  float run = 0;
  for (size_t i = 0; i < lights.size(); ++i) {
    run += connection_weight(lights, p, i);
    if (run > u * total) {
      light = i;
      break;
    }
  }
  const float pick = connection_weight(lights, p, light) / total;
  const LocalLights::Emission e = lights.emit(light, numbers.at(1));
  if (!(pick > 0) || !(e.pdf > 0) || !(max_component(e.intensity) > 0)) return vec3(0);
  const SurfaceHit y = scene_.intersect(lights.position(light), e.direction);
  if (!y.hit || y.back_face || max_component(y.material->albedo) <= 0) return vec3(0);
  // Densities per unit area at y: the light's (pick x emission pdf x cos / d^2) and the path's.
  const float cos_light = -glm::dot(y.normal, e.direction);
  const vec3 x = y.position + y.normal * scene_.ray_epsilon(y.position);
  if (vertices) {
    vertices->lamps |= TimeMask(1) << t;
    vertices->lamp[t] = {y.position,
                         y.normal,
                         y.material->albedo * kInvPi * e.intensity / (pick * e.pdf),
                         pick * e.pdf * cos_light / (y.t * y.t),
                         0.0f,
                         0.0f,
                         static_cast<uint32_t>(light)};
  }
  float distance = 0, cos_p = 0;
  if (!sees_first(p, y, distance, cos_p)) return vec3(0);
  const float share = local_connection_share(t);
  const float theirs = share * pick * e.pdf * cos_light / (y.t * y.t);
  const float mine_path = path_area_pdf(lights, x, y.normal, light, cos_p, distance);
  // (1/4) f / pdf with f = (albedo / pi) (I cos_light / d_light^2) cos_p / distance^2 per unit area.
  const vec3 f_over_pdf =
      y.material->albedo * kInvPi * e.intensity * (cos_p / (distance * distance) / (share * pick * e.pdf));
  return 0.25f * f_over_pdf * power_heuristic(theirs, mine_path);
}

vec3 IrradianceIntegrator::vertex_connection(size_t t, const vec3& x, const vec3& n, const vec3& brdf,
                                             const LightVertices& vertices) const {
  // One of the two vertices at most (a sample makes one connection of a time).
  const bool lamp = (vertices.lamps >> t) & 1;
  const bool emitter = !lamp && vertices.has_emitter && connects_emitter(t, vertices.choose);
  if (!lamp && !emitter) return vec3(0);
  const LightVertex& y = lamp ? vertices.lamp[t] : vertices.emitter;
  const vec3 to_y = y.position - x;
  const float distance = glm::length(to_y);
  if (!(distance > 0)) return vec3(0);
  const vec3 d = to_y / distance;
  const float cos_x = glm::dot(n, d), cos_y = -glm::dot(y.normal, d);
  if (!(cos_x > 0) || !(cos_y > 0)) return vec3(0);
  const float tmax = distance - 2 * scene_.ray_epsilon(y.position);
  if (!(tmax > 0) || scene_.occluded(x, d, tmax)) return vec3(0);
  // The path's density per unit area at y: x's cosine bounce.
  const float y_by_path = cos_x * kInvPi * cos_y / (distance * distance);
  const vec3 geometry = brdf * (cos_x * cos_y / (distance * distance));
  if (lamp) {
    // The path's pick of the lamp at y, as its next event there makes it (incoming()).
    const LocalLights& lights = times_[t].local;
    const vec3 at = y.position + y.normal * scene_.ray_epsilon(y.position);
    const float pick_at_y = settings_.lights_by_contribution
                                ? light_probability_by_contribution(lights, at, y.normal, y.light)
                                : lights.pick_probability(y.light);
    const float share = local_connection_share(t);
    const float weight = power_heuristic(share * y.light_area_pdf, y_by_path * pick_at_y);
    return geometry * y.weight * (weight / share);
  }
  const float share = times_[t].emitter_share * (1 - local_connection_share(t));
  const double mine = static_cast<double>(share) * y.light_area_pdf;
  const double by_event = static_cast<double>(y_by_path) * times_[t].emitter_share * y.e_from_y;
  const double by_bounce = static_cast<double>(y_by_path) * y.e_by_bounce;
  return geometry * y.weight * (three_way(mine, by_event, by_bounce) / share);
}

}  // namespace bakefarm
