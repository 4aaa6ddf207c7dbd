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

__all__ = ["FINAL_TARGET", "FINAL_MIN_SAMPLES", "quality_settings"]

FINAL_TARGET = 0.01
FINAL_MIN_SAMPLES = 64


def quality_settings(quality: str, lighting: dict | None) -> dict:
    """Extra job ``settings`` for a quality and a lighting block (the job's physical form);
    ``lighting`` is None for products that have none (ao, height): those bake as before."""
    if quality != "final" or lighting is None:
        return {}
    return {"target_rel_error": FINAL_TARGET, "min_samples": FINAL_MIN_SAMPLES}
