// light_pick.cpp: the local light of a vertex by its unshadowed contribution (light_pick.h).
#include "bake/light_pick.h"

namespace bakefarm {
namespace {

float contribution(const LightSample& s, const vec3& n) {
  return luminance(s.irradiance) * max_of(glm::dot(n, s.direction), 0.0f);
}

}  // namespace

bool pick_light_by_contribution(const LocalLights& lights, const vec3& x, const vec3& n, float u, LightSample& out,
                                float& pick_weight, size_t* index) {
  // Two passes of the same sums in the same order (no buffer): the total, then the light whose
  // running sum first passes u x total.
  float total = 0;
  for (size_t i = 0; i < lights.size(); ++i) total += contribution(lights.evaluate(i, x), n);
  if (!(total > 0)) return false;
  const float target = u * total;
  float run = 0;
  size_t chosen = lights.size();
  float weight = 0;
  for (size_t i = 0; i < lights.size(); ++i) {
    const LightSample s = lights.evaluate(i, x);
    const float c = contribution(s, n);
    if (!(c > 0)) continue;
    chosen = i;  // the last light with a contribution, should rounding leave run below target
    weight = c;
    out = s;
    run += c;
    if (run > target) break;
  }
  if (chosen == lights.size()) return false;
  pick_weight = total / weight;
  if (index) *index = chosen;
  return true;
}

float light_probability_by_contribution(const LocalLights& lights, const vec3& x, const vec3& n, size_t index) {
  // The same sum, in the same order, as the pick: its probability is its share exactly.
  float total = 0, mine = 0;
  for (size_t i = 0; i < lights.size(); ++i) {
    const float c = contribution(lights.evaluate(i, x), n);
    total += c;
    if (i == index) mine = c;
  }
  return total > 0 ? mine / total : 0.0f;
}

}  // namespace bakefarm
