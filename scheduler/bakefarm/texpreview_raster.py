"""The contact sheet and the vertical section of bakefarm.texpreview, drawn with numpy
(:mod:`bakefarm.raster`) instead of matplotlib: the same layout, colour maps, scales and marks
(north up, west left, one false-colour scale with its bar, texels inside geometry cyan or
magenta, level heights dashed, the highest geometry black), in tens of milliseconds.

The section is the trilinear lookup of :mod:`bakefarm.sampler` evaluated once per level along
the line (bilinear at each column) and blended per row with the lod of that row's height: the
definition of the lookup, computed in N * width lookups instead of width * height.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .raster import BLACK, WHITE, Canvas, to_rgb8, write_png

__all__ = ["raster_contact_sheet", "raster_section"]

PANEL = 256  # px a side of a contact-sheet panel (a 512 level shows every other texel)
GREY = (140, 140, 140)
FONT = 11
SMALL = 9


def _bilinear(level: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """:func:`bakefarm.sampler.bilinear` of a few points: the four texels gathered first, then in
    float64 (the same numbers, without converting the whole level)."""
    s_v, s_u = level.shape[0], level.shape[1]
    fx, fy = np.asarray(u, np.float64) * s_u - 0.5, np.asarray(v, np.float64) * s_v - 0.5
    x0, y0 = np.floor(fx), np.floor(fy)
    tx, ty = (fx - x0)[..., None], (fy - y0)[..., None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    xa, xb = np.clip(x0, 0, s_u - 1), np.clip(x0 + 1, 0, s_u - 1)
    ya, yb = np.clip(y0, 0, s_v - 1), np.clip(y0 + 1, 0, s_v - 1)

    def at(y, x):
        return level[y, x].astype(np.float64)

    top = at(ya, xa) * (1.0 - tx) + at(ya, xb) * tx
    bot = at(yb, xa) * (1.0 - tx) + at(yb, xb) * tx
    return top * (1.0 - ty) + bot * ty


def _rgb8(rgba) -> tuple[int, int, int]:
    return tuple(int(round(c * 255.0)) for c in rgba[:3])


def _luminance(rgb: np.ndarray) -> np.ndarray:
    return 0.2126 * rgb[..., 0] + 0.7152 * rgb[..., 1] + 0.0722 * rgb[..., 2]


def _log_range(values: Sequence[np.ndarray]) -> tuple[float, float]:
    """The range of the log scale: as bakefarm.texpreview's (percentiles 1 and 99.5)."""
    pos = np.concatenate([v[np.isfinite(v) & (v > 0)].ravel() for v in values] or [np.ones(1)])
    if pos.size == 0:
        pos = np.ones(1)
    lo, hi = np.percentile(pos, [1.0, 99.5])
    lo = max(float(lo), float(hi) * 1e-4, 1e-6)
    return lo, max(float(hi), lo * 1.01)


class _Scale:
    """Value -> [0, 1] (linear or log; NaN, and <= 0 on a log scale, stay NaN) and the ticks."""

    def __init__(self, lo: float, hi: float, log: bool):
        self.lo, self.hi, self.log = lo, hi, log

    def __call__(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, np.float64)
        if self.log:
            with np.errstate(divide="ignore", invalid="ignore"):
                lv = np.where(v > 0, np.log(np.where(v > 0, v, 1.0)), np.nan)
            return (lv - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (v - self.lo) / (self.hi - self.lo)

    def ticks(self) -> list[float]:
        if self.log:
            out = []
            for e in range(math.floor(math.log10(self.lo)), math.ceil(math.log10(self.hi)) + 1):
                out += [m * 10.0 ** e for m in (1, 2, 5) if self.lo <= m * 10.0 ** e <= self.hi]
            return out or [self.lo, self.hi]
        return [self.lo + (self.hi - self.lo) * i / 4 for i in range(5)]


def _colour_bar(c: Canvas, x: int, y: int, h: int, scale: _Scale, cmap: str, label: str) -> None:
    t = 1.0 - (np.arange(h) + 0.5) / h  # top = the highest value
    c.paste(np.repeat(to_rgb8(t, cmap)[:, None, :], 18, axis=1), x, y)
    c.rect(x, y, 18, h, BLACK)
    for v in scale.ticks():
        ty = y + int(round((1.0 - float(scale(np.array([v]))[0])) * (h - 1)))
        c.hline(x + 18, x + 22, ty, BLACK)
        c.text(x + 25, ty + 4, f"{v:.3g}", size=SMALL)
    c.text(min(x, c.width - 6), y - 8, label, size=SMALL, align="right" if x + 160 > c.width else "left")


def _panel_pixels(data: np.ndarray, w: int, h: int) -> np.ndarray:
    """Nearest-neighbour resample of a level (row 0 = z0) to w x h px."""
    rows = np.minimum(((np.arange(h) + 0.5) * data.shape[0] / h).astype(np.intp), data.shape[0] - 1)
    cols = np.minimum(((np.arange(w) + 0.5) * data.shape[1] / w).astype(np.intp), data.shape[1] - 1)
    return data[rows][:, cols]


def raster_contact_sheet(product: str, levels: Sequence[np.ndarray], valid: Sequence[np.ndarray] | None,
                         desc: Mapping[str, Any], out_path: Path, min_valid_fraction: float = 0.05) -> Path:
    from .texpreview import INVALID_RGBA

    b = desc["bounds"]
    heights = desc.get("levels") or []
    n = len(levels)
    cols = min(n, 3 if n <= 9 else 4)
    rows = (n + cols - 1) // cols
    aspect = (b["z1"] - b["z0"]) / (b["x1"] - b["x0"])
    pw, ph = PANEL, max(1, int(round(PANEL * aspect)))
    left, top, hgap, vgap = 64, 72, 44, 58
    width = left + cols * pw + (cols - 1) * hgap + 150
    height = top + rows * ph + (rows - 1) * vgap + 48
    if product == "irradiance":
        shown = [_luminance(np.asarray(lv, np.float64)[..., :3]) for lv in levels]
        scale = _Scale(*_log_range([s[v >= min_valid_fraction] if valid is not None else s
                                    for s, v in zip(shown, valid or [None] * n, strict=False)]), log=True)
        cmap, label = "inferno", "luminance of A (W/m^2, log scale)"
    elif product == "ao":
        shown = [np.asarray(lv, np.float64)[..., 0] for lv in levels]
        scale, cmap, label = _Scale(0.0, 1.0, False), "viridis", "AO: unoccluded fraction"
    else:
        shown = [np.where(np.asarray(lv)[..., 0] > -9999.0, np.asarray(lv, np.float64)[..., 0], np.nan)
                 for lv in levels]
        fin = np.concatenate([s[np.isfinite(s)] for s in shown] or [np.zeros(1)])
        lo, hi = (float(fin.min()), float(fin.max())) if fin.size else (0.0, 1.0)
        scale, cmap, label = _Scale(lo, max(hi, lo + 1e-3), False), "terrain", "highest geometry (m); black = none"
    c = Canvas(width, height)
    tod = f" {desc['tod']}" if desc.get("tod") else ""
    c.text(width // 2, 22, f"{desc['zone']}{tod}: {product}, {n} level{'s' if n > 1 else ''} "
                           f"({desc.get('samples')} samples/texel)", size=13, align="center")
    if valid is not None and product != "height":
        c.rect(10, 34, 22, 10, _rgb8(INVALID_RGBA[product]), fill=True)
        c.text(38, 43, "inside geometry (filled)", size=SMALL)
    for k in range(n):
        x = left + (k % cols) * (pw + hgap)
        y = top + (k // cols) * (ph + vgap)
        rgb = to_rgb8(scale(_panel_pixels(shown[k], pw, ph)), cmap)
        if valid is not None and product != "height":
            bad = _panel_pixels(np.asarray(valid[k]) < min_valid_fraction, pw, ph)
            rgb[bad] = _rgb8(INVALID_RGBA[product])
        c.paste(rgb, x, y)
        c.rect(x - 1, y - 1, pw + 2, ph + 2, BLACK)
        s = levels[k].shape[0]
        title = f"L{k}  {s}x{s}"
        if product != "height" and k < len(heights):
            title = f"L{k}  h = {heights[k]:g} m  ({s}x{s})"
        c.text(x + pw // 2, y - 8, title, size=FONT, align="center")
        if k % cols == 0:  # north up: z0 at the top
            c.text(x - 4, y + 8, f"{b['z0']:g}", size=SMALL, align="right")
            c.text(x - 4, y + ph, f"{b['z1']:g}", size=SMALL, align="right")
            c.text(x - 4, y + ph // 2 + 4, "z (m)", size=SMALL, align="right")
        if k // cols == rows - 1 or k + cols >= n:
            c.text(x, y + ph + 14, f"{b['x0']:g}", size=SMALL)
            c.text(x + pw, y + ph + 14, f"{b['x1']:g}", size=SMALL, align="right")
            c.text(x + pw // 2, y + ph + 14, "x (m, east)", size=SMALL, align="center")
    bar_x = left + cols * pw + (cols - 1) * hgap + 30
    _colour_bar(c, bar_x, top + 14, max(40, height - top - 80), scale, cmap, label)
    return write_png(out_path, c.px)


def raster_section(tex, hmap: np.ndarray | None, line, out_path: Path) -> Path:
    """The vertical section of ``tex`` (a :class:`bakefarm.sampler.ZoneTexture`) along ``line``."""
    desc = tex.description
    (xa, za), (xb, zb) = line
    heights = tex.heights
    top = heights[-1] * 1.15 if heights[-1] > 0 else 10.0
    bottom = min(0.0, heights[0] - 1.0)
    zoom_top = min(top, max(heights[min(len(heights) - 1, 4)] * 1.25, 8.0))
    width, height, left, pw, ph = 900, 640, 64, 710, 232
    t = (np.arange(pw) + 0.5) / pw
    u, v = tex.uv(xa + (xb - xa) * t, za + (zb - za) * t)
    along = [_bilinear(lv, u, v) for lv in tex.levels]  # (pw, C) at each level height
    dist = float(np.hypot(xb - xa, zb - za))
    irr = desc["product"] == "irradiance"

    def field(ytop: float) -> tuple[np.ndarray, np.ndarray]:
        ys = ytop - (np.arange(ph) + 0.5) / ph * (ytop - bottom)  # row 0 at the top
        lod = tex.lod(ys)
        l0 = np.minimum(np.floor(lod).astype(np.intp), tex.num_levels - 1)
        l1 = np.minimum(l0 + 1, tex.num_levels - 1)
        f = (lod - l0)[:, None, None]
        stack = np.stack(along)  # (N, pw, C)
        vals = (1.0 - f) * stack[l0] + f * stack[l1]
        if irr:
            free = vals[..., 3] if vals.shape[2] > 3 else np.ones(vals.shape[:2])
            return _luminance(vals[..., :3]), free
        return vals[..., 0], np.ones(vals.shape[:2])

    panels = [(58, top, "full height"), (352, zoom_top, "near the ground")]
    fields = [field(ytop) for _, ytop, _ in panels]
    if irr:
        scale = _Scale(*_log_range([img[free >= 0.5] for img, free in fields[:1]]), log=True)
        cmap, label = "inferno", "luminance of A (W/m^2, log scale)"
    else:
        scale, cmap, label = _Scale(0.0, 1.0, False), "viridis", "AO"
    c = Canvas(width, height)
    tod = f" {desc['tod']}" if desc.get("tod") else ""
    c.text(width // 2, 22, f"{desc['zone']}{tod}: vertical section of the trilinear lookup "
                           f"(grey: inside geometry)", size=13, align="center")
    prof = None
    if hmap is not None:
        b = desc["bounds"]
        s = hmap.shape[0]
        xs, zs = xa + (xb - xa) * t, za + (zb - za) * t
        ix = np.clip(((xs - b["x0"]) / (b["x1"] - b["x0"]) * s).astype(int), 0, s - 1)
        iz = np.clip(((zs - b["z0"]) / (b["z1"] - b["z0"]) * s).astype(int), 0, s - 1)
        prof = np.where(hmap[iz, ix] > -9999.0, hmap[iz, ix], np.nan)
    for (y, ytop, title), (img, free) in zip(panels, fields, strict=True):
        rgb = to_rgb8(scale(img), cmap)
        rgb[free < 0.5] = GREY
        c.paste(rgb, left, y)
        c.rect(left - 1, y - 1, pw + 2, ph + 2, BLACK)
        c.text(left + pw // 2, y - 7, title, size=SMALL, align="center")

        def row(h: float, y=y, ytop=ytop) -> int:
            return y + int(round((ytop - h) / (ytop - bottom) * ph))

        last_label = -np.inf
        for k, h in enumerate(heights):
            if bottom <= h <= ytop:
                c.hline(left, left + pw, row(h), WHITE, dash=4)
                if h - last_label >= 0.035 * (ytop - bottom):  # labels must not overlap
                    c.text(left + pw - 3, row(h) - 2, f"L{k} {h:g} m", size=SMALL - 1, color=WHITE, align="right")
                    last_label = h
        if prof is not None:
            rows = np.where(np.isfinite(prof), (y + (ytop - prof) / (ytop - bottom) * ph), np.nan)
            rows = np.where((rows >= y) & (rows < y + ph), rows, np.nan)
            c.polyline(left + np.arange(pw), rows, BLACK)
        for i in range(5):
            h = bottom + (ytop - bottom) * i / 4
            c.hline(left - 5, left - 1, row(h), BLACK)
            c.text(left - 7, row(h) + 4, f"{h:.3g}", size=SMALL, align="right")
        c.text(14, y + ph // 2, "y (m)", size=SMALL)
    for i in range(5):
        d = dist * i / 4
        c.text(left + int(round(pw * i / 4)), 352 + ph + 14, f"{d:.4g}", size=SMALL, align="center")
    c.text(left + pw // 2, 352 + ph + 30, f"distance along ({xa:g}, {za:g}) -> ({xb:g}, {zb:g}) (m)",
           size=SMALL, align="center")
    _colour_bar(c, 800, 80, 470, scale, cmap, label)
    return write_png(out_path, c.px)
