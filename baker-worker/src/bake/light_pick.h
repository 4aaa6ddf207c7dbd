// light_pick.h: the local light a path vertex samples, chosen by its unshadowed contribution
// there (settings.lights_by_contribution) instead of by its power over the whole zone.
//
// At night a zone has tens of point and spot lights. Picked by power, the spot light that lights
// the patch under a vertex is chosen in about one vertex of thirty (harbour: 20 point and 13
// spot lights) and then weighted thirty times: the bounce off a spot-lit patch, most of the
// light at the noisiest points, is heavy-tailed even when the path finds the patch. Picked in
// proportion to intensity x spot falloff / d^2 x cos at the vertex (no rays: every light is
// evaluated, a few flops each), the light that lights the vertex is nearly always the one
// chosen. Unbiased: a light that can add anything there has a positive weight, and the estimate
// is divided by the probability it was chosen with.
#pragma once

#include "bake/lights.h"

namespace bakefarm {

// One light for the surface point x with normal n, u in [0, 1): false when no light reaches x
// unshadowed from the front (then none can add light). `pick_weight` is 1 / its probability.
bool pick_light_by_contribution(const LocalLights& lights, const vec3& x, const vec3& n, float u, LightSample& out,
                                float& pick_weight, size_t* index = nullptr);
// The probability with which pick_light_by_contribution chooses light `index` at x.
float light_probability_by_contribution(const LocalLights& lights, const vec3& x, const vec3& n, size_t index);

}  // namespace bakefarm
