"""Which estimator each bake quality uses (docs/job-format.md, "Estimators").

``preview`` is plain path tracing, as before. ``final`` adds adaptive sampling (a texel stops
once the relative standard error of its mean is at most ``FINAL_TARGET``; ``samples`` stays the
most it may take) and, when the time of day has a sun, the two-pass radiance-cache estimator.
Why, from the charts of ``make bench-accuracy`` (docs/results/accuracy.md): at equal error the
cache is the fastest estimator in every sunlit scene, and adaptive sampling saves the samples of
texels that converge early (open sky, flat streets) everywhere; at night, where emissive signs
are found only by chance hits, cached fireflies spread over whole cells and the cache loses to
the path tracer, so night keeps the path tracer (with adaptive sampling).
"""

from __future__ import annotations

__all__ = ["FINAL_TARGET", "FINAL_MIN_SAMPLES", "quality_settings"]

FINAL_TARGET = 0.02
FINAL_MIN_SAMPLES = 32


def quality_settings(quality: str, lighting: dict | None) -> dict:
    """Extra job ``settings`` for a quality and a lighting block (the job's physical form)."""
    if quality != "final" or lighting is None:
        return {}
    settings = {"target_rel_error": FINAL_TARGET, "min_samples": FINAL_MIN_SAMPLES}
    sun = lighting.get("sun")
    if sun and max(sun.get("irradiance", [0])) > 0:
        settings.update({"estimator": "cache", "cache_samples": 4})
    return settings
