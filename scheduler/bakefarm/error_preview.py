"""The per-texel error of a bake, as numbers and as a picture (docs/slices.md, "Error").

The baker states each texel's standard error (``se.*`` channels: the spread of independently
scrambled batches of its samples, baker-worker/src/bake/adaptive.h). ``relative_error`` turns
a level's channels into one relative error per texel: for irradiance the luminance-weighted sum
of the channels' standard errors over the luminance (an upper bound of the luminance's relative
error, equal to it when the channels' errors move together, as they do: one path carries all
three); for ao the standard error over the value. ``write_error_preview_png`` shows it on a
fixed logarithmic scale, so previews of different bakes compare: 0.1 % or less black, 10 % or
more white, texels without a baked value (filled, or no light) blue.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .slices import PREVIEW_MIN_SIZE, LevelImage, _write_atomic

__all__ = ["ERROR_SCALE", "relative_error", "write_error_preview_png"]

ERROR_SCALE = (1e-3, 1e-1)  # the preview's black and white
_LUMA = (0.2126, 0.7152, 0.0722)
_NO_VALUE = (40, 70, 160)  # filled, or no light: no relative error to show


def relative_error(img: LevelImage) -> np.ndarray:
    """float64 (size, size): stated relative standard error per texel; NaN where the texel has
    no baked value (filled from neighbours) or a mean of 0."""
    v = np.asarray(img.values, np.float64)
    if img.product == "irradiance":
        se = sum(w * np.asarray(img.stats[f"se.{c}"], np.float64) for w, c in zip(_LUMA, "RGB", strict=True))
        mean = sum(w * v[:, :, i] for i, w in enumerate(_LUMA))
    elif img.product == "ao":
        se = np.asarray(img.stats["se.Y"], np.float64)
        mean = v[:, :, 0]
    else:
        raise ValueError(f"{img.product} has no error statistics")
    baked = np.ones(mean.shape, bool) if img.filled is None else ~np.asarray(img.filled, bool)
    ok = baked & (mean > 0) & np.isfinite(se)
    out = np.full(mean.shape, np.nan)
    out[ok] = se[ok] / mean[ok]
    return out


def write_error_preview_png(path: Path | str, img: LevelImage) -> Path:
    """8-bit RGB, north up as the other previews, levels under 256 texels enlarged."""
    rel = relative_error(img)
    lo, hi = np.log(ERROR_SCALE[0]), np.log(ERROR_SCALE[1])
    known = np.isfinite(rel)
    t = np.zeros(rel.shape)
    t[known] = np.clip((np.log(np.maximum(rel[known], 1e-12)) - lo) / (hi - lo), 0.0, 1.0)
    grey = np.floor(t * 255.0 + 0.5).astype(np.uint8)
    pix = np.repeat(grey[:, :, None], 3, axis=2)
    pix[~known] = _NO_VALUE
    f = max(1, PREVIEW_MIN_SIZE // img.size)
    if f > 1:
        pix = np.repeat(np.repeat(pix, f, axis=0), f, axis=1)
    pix = np.ascontiguousarray(pix)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w, c = pix.shape
    spec = oiio.ImageSpec(w, h, c, oiio.UINT8)
    spec.attribute("DateTime", "")
    return _write_atomic(path, spec, pix)
