"""Which estimator each bake quality uses (docs/job-format.md, "Estimators").

``preview`` is plain path tracing, as before. ``final`` is the path tracer with adaptive sampling:
a texel of level k stops at the first check (512, 768, 1,024, 1,536 samples) where the stated standard error
of its luminance (the spread of 8 independently scrambled batches) is at most
``FINAL_TARGET * FINAL_LEVEL_FACTOR ** k`` of its mean, and takes ``FINAL_SAMPLES`` (a zone's
``[quality.final] samples``) at most. A zone may set its own level-0 target, one target a level,
and the first check (``[quality.final]``, docs/asset-format.md).

Final quality from the chart (issue 13 item 5). The aim: median per-texel error <= 1 % and p95
<= 5 % against a converged reference. ``python -m bakefarm_tools.bench.accuracy_final`` (also the
end of ``make bench-accuracy``; docs/results/accuracy-final.md) bakes the benchmark's sub-zones
(64 m, 1 m texels at level 0, seven levels) with each candidate and compares every texel with a
16,384-sample reference (its own median error 0.25-0.37 % by day). CPU s, median / p95 %:

===============================  ================  ================  =================  ================
candidate                        harbour noon      Delft dawn        downtown noon      oldtown noon
===============================  ================  ================  =================  ================
final before (1 % from 64, 256)  0.46 2.36 / 9.1   0.58 2.05 / 8.2   1.46 2.73 / 10.7   0.64 2.47 / 8.8
path 1024                        2.54 1.06 / 4.2   2.53 0.94 / 3.7   6.27 1.30 / 5.1    3.48 1.13 / 3.8
path 2048                        5.21 0.76 / 2.9   5.09 0.65 / 2.6   11.63 0.91 / 3.4   7.11 0.77 / 2.7
1.5 % x 2^(-k/2), 2048           3.35 0.98 / 3.2   3.35 0.96 / 3.4   8.70 1.08 / 3.8    4.09 0.98 / 3.3
1.25 % x 2^(-k/2), 2048          3.52 0.90 / 3.1   3.59 0.87 / 3.2   10.15 1.02 / 3.6   4.29 0.89 / 3.1
1.25 % x 2^(k/2), 2048           3.25 0.99 / 3.7   2.99 1.05 / 4.0   9.11 1.08 / 3.9    3.89 0.98 / 3.7
1 %, 2048                        3.74 0.83 / 2.9   4.14 0.80 / 3.0   10.05 0.96 / 3.4   4.75 0.84 / 2.8
===============================  ================  ================  =================  ================

The default, 1 % x 2^(-k/2) from 64 samples, at most 2,048: the cheapest candidate that meets the
aim in every zone by day with emitter next-event estimation on (1.25 % without it is 10 % cheaper
by day and also meets it, but nearly doubles the night's error: below). It and 1 % at every level
agree on a shared 4,096-sample reference in downtown, harbour and Delft: median within 0.02 and
p95 within 0.12 points, CPU within the noise (the upper levels are small; docs/results.md,
"Final quality from the chart").

- The cap did the work at 256: the old final was plain 256-sample path tracing. The median needs
  about 2,000 samples' worth where texels are not converged, so the most is 2,048 and the target
  decides which texels stop early: 0.67-0.86 of plain 2,048-sample path tracing's CPU.
- The median is the binding bound; p95 is met with room by every candidate of 2,048 samples.
  1.5 % and 1.25 % meet it in harbour, Delft and oldtown but not in downtown, the noisiest zone.
- The per-level rule: a runtime lookup is bilinear in the two slices around its height and
  linear between them, so its noise is sum_k a_k t_k^2 (a_k: the weight lookups give level k, t_k
  its texels' error), while level k costs N_k / t_k^2 with N_k = N_0 / 4^k texels. The least cost
  for a given lookup noise is t_k ~ (N_k / a_k)^(1/4): 2^(-k/2) when lookups spread over the
  levels, finer targets up the chain, cheap because those levels are small. Measured at random
  free-space points (1/2 near the ground), 1.5 %: lookup median / p95 0.62 / 2.48 % (harbour) and
  0.45 / 1.67 % (Delft) with 2^(-k/2), against 0.82 / 2.73 and 0.77 / 2.19 % for one target at
  every level, for 1-8 % more CPU; the reverse rule (2^(k/2)) saves 7-17 % and has two to three
  times the lookup error (p95 7.2 % at harbour, 10.3 % downtown, against 2.5 and 3.0 %). A target
  relative to the level median (so that dark texels stop sooner) needs an absolute stopping rule,
  which the worker does not have.
- The first check (32, 64 or 128 samples) changes neither error nor time beyond the noise (no
  texel is converged at 64); 64 stays. Emitter next-event estimation stays on: by day it costs
  4-8 % CPU (downtown's median reads 1.03 % with it, 0.96 % without, at 1.25 %); at night it is
  what lets emitters converge (7.7 / 39 % with it, 12.0 / 71 % without). ``validity`` stays
  ``paired``: ``w_only`` reads the unreachable insides of open shells as black (p95 14 % at
  harbour against the paired reference).
- Night (harbour: local lights, emissive signs): the reference itself is at 5.1 % median at
  16,384 samples; the bake at 2,048 reads 7.7 / 39 % against it, 20.9 / 90 % at 256, falling as
  samples^-0.5, so the aim would take 50-100x the samples: no default reaches it (every texel runs
  to the cap, adaptive or not). Night bakes get the same settings; that is for light sampling.
- Cost: 7-8x the CPU of the old final (1 % at every level: 3.74 against 0.46 s at harbour, 10.05
  against 1.46 s at downtown).

The first check at 512 samples and two checks a doubling (session 10; ``FINAL_MIN_SAMPLES``,
``FINAL_CHECK_STEPS``). Early stops were biased: a texel whose first samples miss a rare path (a
thin sunlit facade under a low sun; a dark one at noon) has batches that agree, so its stated error
is small exactly when its reading is off. With the first check at 64, 44 % of Delft's level-0
texels at dawn stopped there, their real error twice what they stated (1.73 against 0.87 %) and
0.66 % low, and the level read 0.38 % low; at noon Delft's levels 0-2 read 0.26-0.51 % high, their
stated error 0.36-0.70 of the real one. Measured on whole levels (``python -m
bakefarm_tools.bench.adaptive_level0 BAKE_DIR [--level K]``: every texel against a 4,096-sample
bake of its own seed; cost in rays, which repeat, where the worker's seconds of one work differ by
up to 15 % between runs), median / p95 %, bias %, stated / actual error, rays against the first
check at 64:

===============================  ==========================  ==========================  ==========================
first check                      harbour noon L0             downtown noon L0            Delft dawn L0
===============================  ==========================  ==========================  ==========================
64 (before)                      0.62 / 2.1 -0.08 0.91 1.00  0.76 / 3.1 -0.01 0.95 1.00  0.76 / 2.8 -0.38 0.62 1.00
256                              0.57 / 2.0 -0.01 0.95 1.06  0.76 / 3.1 -0.01 0.96 1.02  0.54 / 1.9 -0.14 0.82 1.25
256, 2 steps                     0.62 / 2.2 -0.01 0.93 0.95  0.82 / 3.2 -0.02 0.93 0.94  0.57 / 2.0 -0.15 0.82 1.12
512, 2 steps (now)               0.52 / 2.0 -0.01 0.96 1.00  0.80 / 3.1 -0.01 0.94 0.93  0.45 / 1.7 -0.05 0.92 1.30
===============================  ==========================  ==========================  ==========================

Delft noon, 64 -> 512 with 2 steps: L1 +0.51 -> +0.01 %, stated / actual 0.49 -> 0.95, 1.25x rays;
L2 +0.50 -> -0.01 %, 0.36 -> 0.87, 1.02x (256 left L2 at 0.73). 512 is the first check that puts
the stated error within 0.8-1.25 of the real one on every level measured (issue 13's first line)
and leaves no bias above 0.05 %; the two steps pay for part of it (checks half-way between the
doublings: a texel stops nearer the count it needs), and the inside and invalid rules keep their
checks from 64 (a texel inside solids stops as early as before). At level 0 it takes 1.00x, 0.93x
and 1.30x the rays of the first check at 64 on harbour, downtown and Delft's dawn. Fixed counts
(no adaptive stop) lose on the p95 where texels differ most (downtown, 512 samples: 1.45 / 6.5 %;
1,024: 0.98 / 4.3 % for 0.59 of the rays).

AO and the height map (issue 13; session 8, h16final). On a whole zone at final (harbour noon, 2,048
samples for every product) irradiance took 279 CPU s, AO 206 s and the height map 94 s: the
geometry products were half the bake. Each now takes what its own aim needs
(:data:`FINAL_PRODUCT_SAMPLES`, at most the zone's samples), measured by ``python -m
bakefarm_tools.bench.accuracy_geometry`` on the same sub-zones against a converged bake of the
same texels (16,384 samples, its own seed):

- AO, aim: irradiance's, median per-texel error <= 1 % and p95 <= 5 % of the texel's value (with
  the same floor, 0.05 x the level mean): AO scales the engine's ambient light, so its relative
  error is a light error of the same size. Measured against the unoccluded value instead (an
  absolute aim, 1 % / 5 % of AO = 1), 512 samples would do (harbour 0.63 / 2.0 %): a looser aim,
  not taken. AO at final is :data:`FINAL_AO_SETTINGS` (session 9, h17ao): adaptive, 6 % x
  2^(-k/2) from 64 samples, at most 2,048, one error batch. Median / p95 % and rays against plain
  2,048 with 8 batches (the default before), harbour, oldtown, downtown, delft:

  ===============================  ================  ================  ================  ================
  candidate                        harbour           oldtown           downtown          delft
  ===============================  ================  ================  ================  ================
  plain 2048 (8 batches, before)   0.85 / 4.8  1.00  0.91 / 3.4  1.00  0.27 / 1.3  1.00  0.26 / 1.7  1.00
  plain 1024                       1.31 / 6.5  0.50  1.45 / 5.2  0.50  0.45 / 2.1  0.50  0.43 / 2.7  0.50
  plain 2048, 1 batch              0.64 / 4.2  1.00  0.68 / 2.9  1.00  0.13 / 1.0  1.00  0.18 / 1.5  1.00
  plain 1024, 1 batch              0.94 / 5.7  0.50  1.02 / 4.1  0.50  0.20 / 1.4  0.50  0.28 / 2.1  0.50
  1 %, 8 batches, no floor         0.94 / 5.9  0.93
  1 %, 8 batches                   0.93 / 4.8  0.94  0.96 / 3.5  0.93  0.56 / 2.3  0.55  0.51 / 2.3  0.54
  1 %, 4 batches                   0.92 / 4.4  0.84  0.95 / 3.4  0.84  0.56 / 2.5  0.41  0.56 / 2.5  0.44
  5 %, 1 batch                     0.90 / 4.4  0.72  0.85 / 3.2  0.76  0.37 / 1.8  0.32  0.45 / 2.2  0.37
  6 %, 1 batch                     1.01 / 4.5  0.68  1.01 / 3.7  0.57  0.62 / 2.2  0.23  0.65 / 2.6  0.27
  6 % x 2^(-k/2), 1 batch (now)    0.89 / 4.2  0.75  0.94 / 3.3  0.66  0.54 / 1.8  0.29  0.50 / 2.4  0.31
  7 % x 2^(-k/2), 1 batch          1.12 / 4.4  0.64  1.09 / 3.7  0.55  0.63 / 2.3  0.22  0.58 / 2.9  0.26
  ===============================  ================  ================  ================  ================

  Why adaptive AO with 8 batches missed the p95 (1 % from 64: p95 5.9 % at harbour): at 64
  samples (4 antithetic pairs a batch) the stratification can make every batch read the same, so
  the stated error is 0; 36 harbour texels stopped there reading AO 0.25, real 0.28 (11 %). The
  baker now counts an AO texel's stated error as at least one sample's worth, 1 / valid samples
  (adaptive.h, ``sample_range``), so a texel stops only with 1 / target samples agreeing ("floor"
  above; irradiance has none). What is left is harbour's dark texels (median AO 0.33): 89 % of
  its texels run to the cap at 1 %, whatever the rule. One error batch (one Sobol sequence a
  texel, not 8 interleaved ones) is better stratified (the error at 2,048 falls by a quarter to a half); its
  stated error is the pooled sqrt(var / n), which overstates (real / stated median 0.2, p95 0.8 at
  harbour at 6 %), so its target is larger and it still stops only where the error is below it;
  more batches make the error estimate better and the texels worse (1 % with 32 batches, before
  the floor: harbour 1.09 / 5.2 %).
  The finer target up the chain is irradiance's rule (lookups blend the levels; the upper levels
  are small): 6 % at every level misses the median by 0.01 point in harbour and oldtown. The
  whole harbour zone's AO at final: 44.6-47.9 CPU s, was 130-132 s (plain 2,048), 0.32 of the
  samples (docs/results.md, "AO at final, adaptive").
- Height, aim: the highest geometry over the texel (a shelter for rain, CPU-side), at most 1 % of
  texels more than 1 m below the 16,384-ray reference and its p99 shortfall <= 0.25 m. The
  procedural zones (boxes) need few rays: 64 give the reference's heights at every texel of
  harbour and downtown. Delft's real roofs do not: texels > 0.1 m / > 1 m low, p99 shortfall:
  64 rays 2.05 / 1.12 %, 1.14 m; 256 rays 1.25 / 0.71 %, 0.21 m; 2,048 rays 0.49 / 0.27 %, 0.01
  m. So 256, an eighth of the old cost.

The two-pass radiance cache is not faster at the old final error in any of the benchmark's
sub-zones (docs/results/accuracy.md), so it stays an option (``estimator = "cache"``).
"""

from __future__ import annotations

__all__ = ["AO_SETTINGS_KEY", "IRRADIANCE_SETTINGS", "IRRADIANCE_DEFAULTS", "FINAL_TARGET", "FINAL_MIN_SAMPLES",
           "FINAL_CHECK_STEPS", "FINAL_LEVEL_FACTOR", "FINAL_SAMPLES", "FINAL_PRODUCT_SAMPLES", "FINAL_AO_SETTINGS",
           "level_target", "product_samples", "product_description", "product_settings", "quality_settings"]

FINAL_TARGET = 0.01              # level 0's target relative standard error
FINAL_MIN_SAMPLES = 512          # the first check
FINAL_CHECK_STEPS = 2            # convergence checks per doubling of the samples: 512, 768, 1,024, 1,536
FINAL_LEVEL_FACTOR = 2.0**-0.5   # level k's target = FINAL_TARGET * FINAL_LEVEL_FACTOR ** k
FINAL_SAMPLES = 2048             # the most samples a texel takes: a zone's default [quality.final] samples
#: At final quality ao and height take their own samples, each what its own aim needs (the
#: docstring's "AO and the height map"), at most the zone's [quality.final] samples.
FINAL_PRODUCT_SAMPLES = {"ao": 2048, "height": 256}
#: AO at final: adaptive, one error batch (one Sobol sequence a texel, better stratified than 8;
#: its stated error, the pooled sqrt(var / n), overstates a texel's error, hence the large
#: target), level k's target ``target_rel_error * FINAL_LEVEL_FACTOR ** k`` as for irradiance,
#: at most FINAL_PRODUCT_SAMPLES["ao"] (the docstring's "AO and the height map").
FINAL_AO_SETTINGS = {"target_rel_error": 0.06, "min_samples": 64, "error_batches": 1}


def product_samples(product: str, quality: str, samples: int) -> int:
    """The samples a texel of ``product`` takes at ``quality`` when the quality's samples (the
    zone's) are ``samples``: irradiance all of them; at final, ao and height their own
    :data:`FINAL_PRODUCT_SAMPLES`, never more than ``samples`` (a zone that asks fewer gets fewer).
    A bake's explicit sample count (``--samples``) is not the quality's: every product takes it."""
    if quality != "final":
        return samples
    return min(samples, FINAL_PRODUCT_SAMPLES.get(product, samples))


def product_settings(product: str, quality: str, level: int) -> dict:
    """Extra job ``settings`` of a geometry product's job at ``quality`` and ``level``: ao at final
    :data:`FINAL_AO_SETTINGS` with level ``level``'s target; nothing otherwise (preview, height)."""
    if product != "ao" or quality != "final":
        return {}
    target = level_target(FINAL_AO_SETTINGS["target_rel_error"], FINAL_LEVEL_FACTOR, level)
    return {**FINAL_AO_SETTINGS, "target_rel_error": target}


def product_description(product: str, quality: str, levels: int) -> dict:
    """What a manifest and a texture's description say of a geometry product's own estimator
    settings (:func:`product_settings`): level 0's, and ``level_targets`` one a level; empty when
    the product has none (preview, height)."""
    first = product_settings(product, quality, 0)
    if not first:
        return {}
    targets = [product_settings(product, quality, k)["target_rel_error"] for k in range(levels)]
    return {**first, "level_targets": targets}


def level_target(target: float, factor: float, level: int) -> float:
    """The adaptive target of ``level`` when level 0's is ``target`` (six significant digits, so
    that job documents stay short and the same on every machine)."""
    return float(f"{target * factor**level:.6g}")


#: The settings :func:`quality_settings` adds: the irradiance estimator's, so a texture of a
#: geometry-only product (ao, height) leaves them out of its description whatever else its bake
#: baked beside it (a local bake of all products and the farm's one-product bake then agree).
IRRADIANCE_SETTINGS = ("target_rel_error", "min_samples", "check_steps", "level_targets", "lights_by_contribution",
                       "emitters_by_contribution", "light_connections", "connected_vertices")
#: The manifest's settings key for AO's own estimator settings (:func:`product_description`): the
#: AO texture's description takes them in place of irradiance's, the other textures leave it out.
AO_SETTINGS_KEY = "ao_estimator"

#: What every irradiance job carries at every quality.  ``lights_by_contribution``: a path vertex
#: picks its local light by that light's unshadowed contribution there, not by its power over the
#: zone (unbiased; baker-worker/src/bake/light_pick.h).  At night (harbour: 20 point and 13 spot
#: lights) it reaches the path tracer's error in 1/2.7-1/3.1 of the CPU; without local lights it
#: changes no bit (docs/results.md, "Path guiding at night").  The same at every time of day, so the
#: times of a zone still bake in one pass.  ``emitters_by_contribution``: the same for emissive
#: triangles, a cluster of them chosen by its power over its squared distance (lights.h,
#: ``EmissiveTriangles::sample_near``): at harbour's night the signs are most of the variance, and it
#: cuts it 2.5x for 1.03x the rays; by day the same error (docs/results.md, "Signs and lamps at
#: night").  ``light_connections``: each sample also starts at a lamp or an emitter and connects the
#: surface it lights to p (integrators.h): on harbour's whole night 2.6-6.5x less variance per level
#: for 1.5x the CPU; by day 1.05x the rays for the same error (the same section).
#: ``connected_vertices``: the same light's point also connected to the path's first N surface
#: points, the paths of a light tracer with 1 .. N bounces more: at night the noisiest points'
#: light comes over two and three bounces; on harbour's night sub-zone N = 3 takes the RMS error
#: 3.61 -> 2.33 % and the p95 7.04 -> 5.28 % at 4,096 samples for 1.055x the rays (N = 1: 3.26 /
#: 6.20 %, N = 2: 2.46 / 5.57 %; docs/results.md, "Connections to the path's vertices"); by day no
#: bit changes.
IRRADIANCE_DEFAULTS = {"lights_by_contribution": True, "emitters_by_contribution": True, "light_connections": True,
                       "connected_vertices": 3}


def quality_settings(quality: str, lighting: dict | None, level: int | None = 0, zone=None) -> dict:
    """Extra job ``settings`` for a quality, a lighting block (the job's physical form) and a level;
    ``lighting`` is None for products that have none (ao, height): those bake as before. A zone's
    ``[quality.final]`` target_rel_error (level 0's, the levels above by the default rule; or one
    per level) and min_samples override the defaults (``zone.final``: bakefarm.zones.FinalSettings).
    ``level`` None (the manifest): level 0's settings and, given the zone, ``level_targets``."""
    if quality != "final" or lighting is None:
        return {}
    if level is None:
        out = quality_settings(quality, lighting, 0, zone)
        if zone is not None:
            out["level_targets"] = [quality_settings(quality, lighting, k, zone)["target_rel_error"]
                                    for k in range(zone.num_levels)]
        return out
    own = getattr(zone, "final", None)
    if own is not None and own.level_targets:
        target = own.level_targets[level]
    else:
        base = own.target_rel_error if own is not None and own.target_rel_error else FINAL_TARGET
        target = level_target(base, FINAL_LEVEL_FACTOR, level)
    min_samples = own.min_samples if own is not None and own.min_samples else FINAL_MIN_SAMPLES
    return {"target_rel_error": target, "min_samples": min_samples, "check_steps": FINAL_CHECK_STEPS}
