"""Which estimator each bake quality uses (docs/job-format.md, "Estimators").

``preview`` is plain path tracing, as before. ``final`` adds adaptive sampling: a texel stops at
the first check (64, 128 ... samples) where the standard error of its mean is at most
``FINAL_TARGET`` of the mean; ``samples`` stays the most it may take, so no texel gets fewer
samples than it needs for that and none more than before.

The standard error is the baker's honest one since issue 13 (the spread of 8 independently
scrambled batches; the pooled sqrt(var / n) before overstated it 1.1-2x, so almost every texel
ran to the cap). With it a 2 % target stops texels at about 2 % error; 1 % keeps the error of a
final bake near what the cap gives: measured on 32 x 32 windows of every level at noon against a
4,096-sample reference (docs/results.md, "Stated error"), Delft median 1.26 % with 1 % (247
samples a texel on average) against 1.62 % with 2 % (204) and 1.16 % at 256 fixed; downtown,
whose texels are noisier, takes the cap either way.

Why, from the charts of ``make bench-accuracy`` (docs/results/accuracy.md): with the final
sample count, adaptive sampling gives the same error as plain path tracing (texels that stop
early are the ones already converged: open sky, flat streets) in 6-29 % less time, in every
zone and at night. The two-pass radiance cache is not faster at that error in any of the
benchmark's sub-zones (nearest in the dense downtown; its cells cost more than they save where
many small triangles are seen, as on Delft's terrain), so it stays an option
(``estimator = "cache"``), not a default.
"""

from __future__ import annotations

__all__ = ["FINAL_TARGET", "FINAL_MIN_SAMPLES", "FINAL_LEVEL_FACTOR", "FINAL_SAMPLES", "level_target",
           "quality_settings"]

FINAL_TARGET = 0.01       # level 0's target relative standard error
FINAL_MIN_SAMPLES = 64    # the first check
FINAL_LEVEL_FACTOR = 1.0  # level k's target = FINAL_TARGET * FINAL_LEVEL_FACTOR ** k
FINAL_SAMPLES = 256       # the most samples a texel takes: a zone's default [quality.final] samples


def level_target(target: float, factor: float, level: int) -> float:
    """The adaptive target of ``level`` when level 0's is ``target`` (six significant digits, so
    that job documents stay short and the same on every machine)."""
    return float(f"{target * factor**level:.6g}")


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
    return {"target_rel_error": target, "min_samples": min_samples}
