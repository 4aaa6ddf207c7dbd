"""A denoiser for baked slices, as a separate post-process (off by default, not in the bake):
a joint bilateral filter whose range kernel is the texels' own standard errors.

Each valid texel becomes a weighted mean of the valid texels within ``radius`` of it on its
level: spatial weight exp(-d^2 / 2 sigma^2), range weight exp(-(L_i - L_j)^2 / (k^2 (se_i^2 +
se_j^2))) on the luminance, so neighbours that differ by more than their noise explains (a
shadow edge, a wall) are left out, and a converged texel (se = 0) keeps its value: the filter's
bias vanishes as the samples grow. Invalid texels are neither changed nor used (the fill does
them). Its error and bias against a converged reference are measured by
``python -m bakefarm_tools.bench.denoise`` (docs/results.md, "Denoiser"); it stays off while that
bias is not below 1 %.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LUMA", "denoise_level"]

LUMA = np.array([0.2126, 0.7152, 0.0722])


def denoise_level(
    value: np.ndarray, valid: np.ndarray, se2: np.ndarray, radius: int = 2, sigma: float = 1.5, k: float = 2.0
) -> np.ndarray:
    """``value`` (H, W, 3), ``valid`` (H, W) in 0..1 (>= 0.5 counts), ``se2`` (H, W): the squared
    standard error of each texel's luminance. Returns the filtered (H, W, 3)."""
    h, w = valid.shape
    ok = valid >= 0.5
    lum = value @ LUMA
    pad = radius
    vp = np.pad(value, ((pad, pad), (pad, pad), (0, 0)), mode="edge")
    lp = np.pad(lum, pad, mode="edge")
    sp = np.pad(se2, pad, mode="edge")
    op = np.pad(ok, pad, mode="constant", constant_values=False)
    num = np.zeros_like(value)
    den = np.zeros((h, w))
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            ws = np.exp(-(dx * dx + dy * dy) / (2 * sigma * sigma))
            sl = (slice(pad + dy, pad + dy + h), slice(pad + dx, pad + dx + w))
            diff2 = (lp[sl] - lum) ** 2
            noise2 = k * k * (sp[sl] + se2)
            with np.errstate(divide="ignore", invalid="ignore"):
                wr = np.where(noise2 > 0, np.exp(-diff2 / np.where(noise2 > 0, noise2, 1.0)), diff2 == 0)
            wgt = ws * wr * op[sl]
            num += wgt[..., None] * vp[sl]
            den += wgt
    out = value.copy()
    keep = ok & (den > 0)
    out[keep] = num[keep] / den[keep][:, None]
    return out
