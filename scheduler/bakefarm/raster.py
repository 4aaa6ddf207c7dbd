"""A small raster toolkit for preview pictures: colour maps, a canvas, text, PNG files.

The previews of every bake are drawn with it (bakefarm.texpreview): numpy for the pixels,
OpenImageIO for the text (FreeType, the DejaVu Sans that matplotlib ships, so the same font on
every machine) and for the PNG.  Whole arrays, no figure machinery: a contact sheet of a 512
texture's nine levels takes milliseconds where matplotlib took about a second.  No time stamps,
fixed order of operations: the same values give the same bytes.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

__all__ = ["colormap", "to_rgb8", "Canvas", "write_png", "warm_up"]

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)


@functools.cache
def colormap(name: str) -> np.ndarray:
    """The 256 colours (uint8 RGB) of a matplotlib colour map (only its table is used)."""
    import matplotlib

    cm = matplotlib.colormaps[name].resampled(256)
    return np.ascontiguousarray(np.round(cm(np.linspace(0.0, 1.0, 256))[:, :3] * 255.0).astype(np.uint8))


def to_rgb8(t: np.ndarray, cmap: str, bad=BLACK) -> np.ndarray:
    """Colours of ``t`` in [0, 1] (clipped; NaN is ``bad``) as (h, w, 3) uint8."""
    lut = colormap(cmap)
    t = np.asarray(t, np.float64)
    ok = np.isfinite(t)
    idx = np.clip(np.floor(np.where(ok, t, 0.0) * 256.0), 0, 255).astype(np.intp)
    out = lut[idx]
    out[~ok] = bad
    return out


@functools.cache
def _font() -> str:
    """matplotlib's DejaVu Sans, found without importing matplotlib (a third of a second)."""
    import importlib.util

    spec = importlib.util.find_spec("matplotlib")
    roots = list(spec.submodule_search_locations or []) if spec is not None else []
    for root in roots:
        p = Path(root) / "mpl-data" / "fonts" / "ttf" / "DejaVuSans.ttf"
        if p.is_file():
            return str(p)
    raise OSError("DejaVuSans.ttf not found in matplotlib's data (the previews' font)")


def warm_up() -> None:
    """Load what the first picture would (the colour maps' tables, the font): a long-running
    scheduler calls it at start, so no bake's assembly pays for it."""
    for name in ("inferno", "viridis", "terrain"):
        colormap(name)
    _glyphs("0123456789", 11)


@functools.lru_cache(maxsize=512)
def _glyphs(text: str, size: int) -> tuple[np.ndarray, int]:
    """Coverage (h, w) in [0, 1] of ``text`` and the offset of its top above the baseline."""
    font = _font()
    roi = oiio.ImageBufAlgo.text_size(text, size, font)
    if not roi.defined:
        return np.zeros((1, 1), np.float32), 0
    w, h = roi.xend - roi.xbegin + 2, roi.yend - roi.ybegin + 2
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, 1, oiio.FLOAT))
    oiio.ImageBufAlgo.render_text(buf, 1 - roi.xbegin, 1 - roi.ybegin, text, size, font, (1.0,))
    cov = np.asarray(buf.get_pixels(oiio.FLOAT), np.float32).reshape(h, w)
    return np.clip(cov, 0.0, 1.0), 1 - roi.ybegin


class Canvas:
    """An RGB picture (row 0 at the top) to paste images, rectangles, lines and text into."""

    def __init__(self, width: int, height: int, background=WHITE):
        self.px = np.empty((height, width, 3), np.uint8)
        self.px[:] = background

    @property
    def width(self) -> int:
        return self.px.shape[1]

    @property
    def height(self) -> int:
        return self.px.shape[0]

    def paste(self, img: np.ndarray, x: int, y: int) -> None:
        h, w = img.shape[:2]
        self.px[y:y + h, x:x + w] = img[:, :, :3]

    def rect(self, x: int, y: int, w: int, h: int, color, *, fill: bool = False) -> None:
        if fill:
            self.px[y:y + h, x:x + w] = color
            return
        self.px[y, x:x + w] = color
        self.px[y + h - 1, x:x + w] = color
        self.px[y:y + h, x] = color
        self.px[y:y + h, x + w - 1] = color

    def hline(self, x0: int, x1: int, y: int, color, *, dash: int = 0) -> None:
        if not 0 <= y < self.height:
            return
        xs = np.arange(max(0, x0), min(self.width, x1))
        if dash:
            xs = xs[((xs - x0) // dash) % 2 == 0]
        self.px[y, xs] = color

    def polyline(self, xs: np.ndarray, ys: np.ndarray, color) -> None:
        """A line through integer points (x, y); NaN in ``ys`` breaks it.  Columns are joined
        by vertical runs, so the line has no gaps where it is steep."""
        xs = np.asarray(xs, np.int64)
        ys = np.asarray(ys, np.float64)
        for i in range(len(xs)):
            if not np.isfinite(ys[i]):
                continue
            lo = hi = int(round(ys[i]))
            if i + 1 < len(xs) and np.isfinite(ys[i + 1]):
                nxt = int(round(ys[i + 1]))
                lo, hi = min(lo, nxt), max(hi, nxt)
            lo, hi = max(lo, 0), min(hi, self.height - 1)
            if lo <= hi and 0 <= xs[i] < self.width:
                self.px[lo:hi + 1, xs[i]] = color

    def text(self, x: int, y: int, text: str, *, size: int = 11, color=BLACK, align: str = "left",
             valign: str = "baseline") -> int:
        """Draw ``text`` with its baseline at ``y`` (``valign="top"``: its top at ``y``); ``align``
        left, center or right of ``x``.  Returns the width drawn."""
        if not text:
            return 0
        cov, top = _glyphs(text, size)
        h, w = cov.shape
        x0 = x - (w // 2 if align == "center" else w if align == "right" else 0)
        y0 = y if valign == "top" else y - top
        xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + w, self.width), min(y0 + h, self.height)
        if xa >= xb or ya >= yb:
            return w
        c = cov[ya - y0:yb - y0, xa - x0:xb - x0, None]
        region = self.px[ya:yb, xa:xb].astype(np.float32)
        self.px[ya:yb, xa:xb] = np.round(region * (1.0 - c) + np.asarray(color, np.float32) * c).astype(np.uint8)
        return w


def write_png(path: Path | str, pixels: np.ndarray) -> Path:
    """An 8-bit PNG through a temporary file and a rename, without a time stamp."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    px = np.ascontiguousarray(pixels, np.uint8)
    h, w, c = px.shape
    spec = oiio.ImageSpec(w, h, c, oiio.UINT8)
    spec.attribute("DateTime", "")
    spec.attribute("Software", "bakefarm")
    # zlib level 3 without row filters: 3-4 times faster than the defaults (level 6, adaptive
    # filters) and smaller on these pictures, whose flat panels compress well unfiltered
    spec.attribute("png:compressionLevel", 3)
    spec.attribute("png:filter", 8)  # PNG_FILTER_NONE
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise OSError(f"{path}: cannot create a PNG writer: {oiio.geterror()}")
    try:
        if not out.open(str(tmp), spec) or not out.write_image(px):
            raise OSError(f"{path}: cannot write: {out.geterror()}")
    finally:
        out.close()
    os.replace(tmp, path)
    return path
