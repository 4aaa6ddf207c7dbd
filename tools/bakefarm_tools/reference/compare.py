"""Agreement statistics between two independent estimates of A at the same points."""

from __future__ import annotations

import numpy as np

__all__ = ["LUMA", "luminance", "agreement"]

LUMA = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb) -> np.ndarray:
    return np.asarray(rgb, dtype=np.float64) @ LUMA


def agreement(a: dict, b: dict, mask=None) -> dict:
    """z-scores of luminance ``(a - b) / sqrt(se_a^2 + se_b^2)`` per point and the relative bias
    ``sum(a - b) / sum(b)`` with its standard error; ``mask`` selects points.

    A luminance's standard error is the luminance-weighted sum of the channels' (their errors
    move together: one path carries all three). Combining them as independent, sqrt(sum w^2
    se^2), understates it: Mitsuba against itself with two seeds at the Delft dawn points has a
    spread of 2.46 % per point, the independent combination says 1.80 % (rms z 1.36 between two
    runs of the same renderer), the sum 2.54 %."""
    la, lb = luminance(a["mean"]), luminance(b["mean"])
    sa, sb = a["stderr"] @ LUMA, b["stderr"] @ LUMA
    m = np.ones(len(la), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    m &= (sa + sb) > 0
    se = np.sqrt(sa[m] ** 2 + sb[m] ** 2)
    z = (la[m] - lb[m]) / se
    total = lb[m].sum()
    bias = (la[m] - lb[m]).sum() / total if total > 0 else 0.0
    bias_se = np.sqrt((se**2).sum()) / total if total > 0 else 0.0
    n = int(m.sum())
    return {
        "points": n,
        "mean_z": float(z.mean()) if n else 0.0,
        "rms_z": float(np.sqrt((z**2).mean())) if n else 0.0,
        "max_abs_z": float(np.abs(z).max()) if n else 0.0,
        "frac_abs_z_gt3": float((np.abs(z) > 3).mean()) if n else 0.0,
        "rel_bias": float(bias),
        "rel_bias_se": float(bias_se),
        "bias_z": float(bias / bias_se) if bias_se > 0 else 0.0,
        "z": z,
    }
