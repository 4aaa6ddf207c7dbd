"""Region bakes, the maths: which texels a region can show, which tiles to bake, and when the
baked texels are exactly those of a full bake (docs/farm.md, "Region bakes").

A region is (x0, z0, x1, z1) in world metres.  Per level k of a product:

- **footprint_k** (:func:`lookup_footprint`): every texel the runtime lookup
  (:mod:`bakefarm.sampler`: u = (x - x0) / (x1 - x0), ``fx = u * size - 0.5``, texels
  ``floor(fx)`` and ``floor(fx) + 1``, clamped to the level) can touch for any (x, z) of the
  region.  The formula is monotonic in x (and z), so the two corners give it exactly.  A point
  of the region at any height touches levels floor(lod) and floor(lod) + 1, which is every level
  k < N: every level has a footprint.  :func:`footprint` widens it by :data:`ENGINE_PAD` texels
  (the engines compute u, v in float32 and GPUs quantise the filter position: one texel of slack
  keeps their lookups of region points inside it too).
- **support_k** (:func:`support`): the footprint dilated by :data:`SUPPORT_MARGIN` texels and
  rounded out to the level's tile grid: the tiles baked.
- **exactness**: the fill (:func:`bakefarm.slices.fill_invalid`) gives a texel at Chebyshev
  distance p from the nearest valid texel its value in pass p, from values known within
  distance p (pass 1 from valid neighbours, pass p from pass p-1 neighbours), so a footprint
  texel filled inside the stitched support equals the full bake's texel when the square of
  radius p around it (clipped to the level) lies inside the support -- p measured in the
  support, which can only be larger than the full level's: no valid texel the full level has
  nearer is missing from a square that lies inside the support.  :func:`needed_rect` is the
  rectangle those squares need; a support that contains it is exact, one that does not grows
  to it (and, where the support holds no valid texel at all, by its own size) until it does:
  :func:`resolve_support`.  A level with no valid texel at all takes its values from another
  level (:func:`bakefarm.slices.level_from`); that needs whole levels, so every level of the
  product grows to the whole level.  The height product is not filled: each texel is exact
  where it is baked.

Rectangles are half-open texel ranges ``[x0, x1) x [y0, y1)`` (column x from the zone's x0,
row y from its z0, as in the tiles).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..slices import LevelImage, fill_level, level_from

__all__ = ["ENGINE_PAD", "SUPPORT_MARGIN", "Rect", "region_problem", "lookup_footprint", "footprint",
           "tile_round", "support", "fill_distance", "needed_rect", "inexact_texels", "CropFill", "RegionFill",
           "resolve_support", "composite"]

#: texels added around the lookup footprint for the engines' float32 / fixed-point filtering
ENGINE_PAD = 1
#: texels of fill margin around the footprint before rounding out to tiles (the first guess:
#: more is baked only where the check finds the fill reaching further)
SUPPORT_MARGIN = 4


@dataclass(frozen=True, order=True)
class Rect:
    """Texels ``[x0, x1) x [y0, y1)`` of one level."""

    x0: int
    y0: int
    x1: int
    y1: int

    @classmethod
    def whole(cls, size: int) -> Rect:
        return cls(0, 0, size, size)

    @property
    def width(self) -> int:
        return max(0, self.x1 - self.x0)

    @property
    def height(self) -> int:
        return max(0, self.y1 - self.y0)

    @property
    def area(self) -> int:
        return self.width * self.height

    def contains(self, other: Rect) -> bool:
        return self.x0 <= other.x0 and self.y0 <= other.y0 and other.x1 <= self.x1 and other.y1 <= self.y1

    def union(self, other: Rect) -> Rect:
        return Rect(min(self.x0, other.x0), min(self.y0, other.y0), max(self.x1, other.x1), max(self.y1, other.y1))

    def dilate(self, n: int, size: int) -> Rect:
        """``n`` texels more on every side, clipped to a ``size`` x ``size`` level."""
        return Rect(max(0, self.x0 - n), max(0, self.y0 - n), min(size, self.x1 + n), min(size, self.y1 + n))

    def to_json(self) -> dict:
        return {"x": self.x0, "y": self.y0, "width": self.width, "height": self.height}


def region_problem(zone: str, bounds: Sequence[float], region: Sequence[float]) -> str | None:
    """Why ``region`` cannot be baked in a zone with ``bounds`` (x0, z0, x1, z1), or None."""
    x0, z0, x1, z1 = (float(c) for c in region)
    bx0, bz0, bx1, bz1 = (float(c) for c in bounds)
    shown = ",".join(f"{c:g}" for c in (x0, z0, x1, z1))
    zb = ",".join(f"{c:g}" for c in (bx0, bz0, bx1, bz1))
    if not all(math.isfinite(c) for c in (x0, z0, x1, z1)) or not (x0 < x1 and z0 < z1):
        return f"region {shown} is not a rectangle x0,z0,x1,z1 with x0 < x1 and z0 < z1"
    if x1 <= bx0 or x0 >= bx1 or z1 <= bz0 or z0 >= bz1:
        return f"region {shown} is outside zone {zone}'s bounds {zb}"
    if x0 < bx0 or z0 < bz0 or x1 > bx1 or z1 > bz1:
        return f"region {shown} reaches outside zone {zone}'s bounds {zb}"
    return None


def _texel_span(lo: float, hi: float, b0: float, b1: float, size: int) -> tuple[int, int]:
    """The texels ``[first, last + 1)`` the bilinear lookup touches for coordinates in [lo, hi],
    with the sampler's own float64 arithmetic (bakefarm.sampler.ZoneTexture.uv, bilinear)."""
    f_lo = (np.float64(lo) - np.float64(b0)) / (np.float64(b1) - np.float64(b0)) * size - 0.5
    f_hi = (np.float64(hi) - np.float64(b0)) / (np.float64(b1) - np.float64(b0)) * size - 0.5
    first = int(np.clip(np.floor(f_lo), 0, size - 1))
    last = int(np.clip(np.floor(f_hi) + 1, 0, size - 1))
    return first, last + 1


def lookup_footprint(bounds: Sequence[float], size: int, region: Sequence[float]) -> Rect:
    """Every texel of a ``size`` x ``size`` level the lookup of any (x, z) in ``region`` touches."""
    bx0, bz0, bx1, bz1 = (float(c) for c in bounds)
    x0, z0, x1, z1 = (float(c) for c in region)
    cx = _texel_span(x0, x1, bx0, bx1, size)
    cy = _texel_span(z0, z1, bz0, bz1, size)
    return Rect(cx[0], cy[0], cx[1], cy[1])


def footprint(bounds: Sequence[float], size: int, region: Sequence[float], pad: int = ENGINE_PAD) -> Rect:
    """:func:`lookup_footprint` and ``pad`` texels around it (clipped to the level)."""
    return lookup_footprint(bounds, size, region).dilate(pad, size)


def tile_round(rect: Rect, size: int, tile: int) -> Rect:
    """``rect`` rounded out to the tile grid of a level (tiles of ``tile`` texels from 0,
    bakefarm.plan.tiles_for), clipped to the level."""
    return Rect((rect.x0 // tile) * tile, (rect.y0 // tile) * tile,
                min(size, -(-rect.x1 // tile) * tile), min(size, -(-rect.y1 // tile) * tile))


def support(fp: Rect, size: int, tile: int, margin: int = SUPPORT_MARGIN) -> Rect:
    """The first support of a footprint: ``margin`` texels around it, rounded out to tiles."""
    return tile_round(fp.dilate(margin, size), size, tile)


def fill_distance(ok: np.ndarray) -> np.ndarray:
    """Chebyshev (8-neighbour) distance of every texel to the nearest ``ok`` texel: the pass of
    the fill that gives it its value (0: valid).  -1 everywhere when no texel is ok."""
    ok = np.asarray(ok, bool)
    dist = np.where(ok, 0, -1).astype(np.int32)
    if not ok.any():
        return dist
    known = ok.copy()
    d = 0
    h, w = ok.shape
    while not known.all():
        d += 1
        grown = known.copy()  # one 3x3 dilation per pass, as the fill's wavefront
        grown[1:, :] |= known[:-1, :]
        grown[:-1, :] |= known[1:, :]
        rows = grown.copy()
        rows[:, 1:] |= grown[:, :-1]
        rows[:, :-1] |= grown[:, 1:]
        new = rows & ~known
        dist[new] = d
        known = rows
        if d > h + w:  # pragma: no cover - cannot happen: a 3x3 dilation reaches everything
            raise RuntimeError("fill distance did not converge")
    return dist


def needed_rect(fp: Rect, crop: Rect, dist: np.ndarray, size: int, tile: int) -> Rect:
    """The support the footprint ``fp`` needs, given the fill distances ``dist`` of the texels
    of ``crop`` (the stitched support): the crop, plus every footprint texel's square of radius
    its distance, rounded out to tiles.  Where the crop holds no valid texel, the crop grown by
    its own size on every side (the distance is unknown, so the support triples).  Equal to
    ``crop`` when every footprint texel is exact."""
    if not crop.contains(fp):
        raise ValueError(f"the support {crop} does not contain the footprint {fp}")
    d = dist[fp.y0 - crop.y0:fp.y1 - crop.y0, fp.x0 - crop.x0:fp.x1 - crop.x0]
    if (d < 0).any():
        return tile_round(crop.dilate(max(crop.width, crop.height), size), size, tile)
    ys, xs = np.mgrid[fp.y0:fp.y1, fp.x0:fp.x1]
    need = Rect(int((xs - d).min()), int((ys - d).min()), int((xs + d).max()) + 1, int((ys + d).max()) + 1)
    return tile_round(need.dilate(0, size).union(crop), size, tile)


def inexact_texels(fp: Rect, crop: Rect, dist: np.ndarray, size: int) -> int:
    """How many footprint texels' fill squares (clipped to the level) reach outside ``crop``
    (or have no valid texel in it): 0 means every footprint texel equals the full bake's."""
    d = dist[fp.y0 - crop.y0:fp.y1 - crop.y0, fp.x0 - crop.x0:fp.x1 - crop.x0].astype(np.int64)
    ys, xs = np.mgrid[fp.y0:fp.y1, fp.x0:fp.x1]
    inside = ((np.maximum(xs - d, 0) >= crop.x0) & (np.minimum(xs + d + 1, size) <= crop.x1)
              & (np.maximum(ys - d, 0) >= crop.y0) & (np.minimum(ys + d + 1, size) <= crop.y1))
    return int(np.count_nonzero(~inside | (d < 0)))


@dataclass
class CropFill:
    """One level's stitched support, filled: ``values`` (h, w, C) and ``valid`` (h, w) of ``rect``."""

    level: int
    size: int
    rect: Rect
    values: np.ndarray
    valid: np.ndarray
    empty: bool  # no valid texel in the support
    dist: np.ndarray | None = None  # fill_distance of every texel of the support (height: 0)
    inexact: int = 0  # footprint texels the check could not prove (0 in a result)


@dataclass
class RegionFill:
    """What :func:`resolve_support` returns: per level, the support and its filled crop
    (``fills`` empty while tiles are missing: ``missing`` names the supports to bake)."""

    supports: dict[int, Rect]
    fills: dict[int, CropFill]
    rounds: int  # support growths needed
    missing: dict[int, Rect]

    @property
    def complete(self) -> bool:
        return not self.missing


#: ``load(level, rect)`` -> (values (h, w, C), valid (h, w)) of the raw stitched tiles of
#: ``rect``, or None when some of its tiles are not baked yet
Loader = Callable[[int, Rect], "tuple[np.ndarray, np.ndarray] | None"]


def _nearest(k: int, have: Sequence[int]) -> int | None:
    """The level an empty level takes its values from (bakefarm.bake: nearest, finer on ties)."""
    return min(have, key=lambda j: (abs(j - k), j)) if have else None


def resolve_support(product: str, sizes: Mapping[int, int], tile: int, footprints: Mapping[int, Rect],
                    initial: Mapping[int, Rect], load: Loader, min_valid_fraction: float,
                    max_rounds: int = 64) -> RegionFill:
    """Grow the supports until every footprint texel of every level is exact (module docstring).

    Each round stitches and fills every level's support (``load``); a level whose fill squares
    reach past its support grows to :func:`needed_rect`; a level with no valid texel in its
    whole level makes every level whole.  Stops when nothing grows (the result: ``fills``) or
    when a support has tiles that are not baked (``missing``: bake them, call again)."""
    supports = {k: initial[k] for k in sorted(sizes)}
    cache: dict[int, CropFill] = {}
    rounds = 0
    for _ in range(max_rounds):
        missing = {}
        for k, rect in supports.items():
            if k in cache and cache[k].rect == rect:
                continue
            raw = load(k, rect)
            if raw is None:
                missing[k] = rect
                continue
            cache[k] = _fill_crop(product, k, sizes[k], rect, raw, min_valid_fraction)
        if missing:
            return RegionFill(dict(supports), {}, rounds, missing)
        grow: dict[int, Rect] = {}
        for k, rect in supports.items():
            c = cache[k]
            if product == "height":  # not filled: every baked texel is final
                continue
            need = needed_rect(footprints[k], rect, c.dist, sizes[k], tile)
            if need != rect:
                grow[k] = need
        empty_whole = [k for k, r in supports.items() if cache[k].empty and r == Rect.whole(sizes[k])]
        if empty_whole and product != "height":
            grow.update({k: Rect.whole(sizes[k]) for k, r in supports.items() if r != Rect.whole(sizes[k])})
        if not grow:
            fills = {k: _checked(product, cache[k], footprints[k]) for k in supports}
            return RegionFill(dict(supports), _from_levels(product, fills), rounds, {})
        supports.update(grow)
        rounds += 1
    raise RuntimeError(f"the supports did not settle in {max_rounds} rounds")  # pragma: no cover


def _fill_crop(product: str, level: int, size: int, rect: Rect, raw, mvf: float) -> CropFill:
    values, valid = raw
    img = LevelImage(product, level, rect.width, np.asarray(values, np.float32), np.asarray(valid, np.float32))
    filled, res = fill_level(img, mvf)
    dist = np.zeros(img.valid.shape, np.int32) if product == "height" else fill_distance(~res.filled)
    return CropFill(level, size, rect, filled.values.reshape(rect.height, rect.width, -1), img.valid, res.empty,
                    dist)


def _checked(product: str, c: CropFill, fp: Rect) -> CropFill:
    """The exactness check every returned level passes (a bug here fails the bake, it never
    ships a texel that differs from a full bake)."""
    whole = c.rect == Rect.whole(c.size)
    if product != "height" and not (c.empty and whole):
        c.inexact = inexact_texels(fp, c.rect, c.dist, c.size)
        if c.inexact:
            raise AssertionError(f"level {c.level}: {c.inexact} footprint texels are not exact in support {c.rect}")
    return c


def _from_levels(product: str, fills: dict[int, CropFill]) -> dict[int, CropFill]:
    """Levels with no valid texel at all (whole, as resolve_support made them) take the values
    of the nearest level with values, as bakefarm.bake.write_outputs does."""
    if product == "height":
        return fills
    have = [k for k, c in fills.items() if not c.empty]
    out = dict(fills)
    for k, c in fills.items():
        if not c.empty:
            continue
        src = _nearest(k, have)
        target = LevelImage(product, k, c.size, c.values, c.valid)
        source = None if src is None else LevelImage(product, src, fills[src].size, fills[src].values,
                                                     fills[src].valid)
        img = level_from(target, source)
        out[k] = replace(c, values=img.values.reshape(c.size, c.size, -1))
    return out


def composite(product: str, base: np.ndarray, c: CropFill, fp: Rect) -> np.ndarray:
    """Level ``c.level`` of the result: the base texture's level with the footprint's texels
    replaced by the filled support's (irradiance: R, G, B and A = the valid fraction, as
    bakefarm.texture writes them).  float32 (s, s, C)."""
    out = np.array(base, np.float32, copy=True)
    sy = slice(fp.y0 - c.rect.y0, fp.y1 - c.rect.y0)
    sx = slice(fp.x0 - c.rect.x0, fp.x1 - c.rect.x0)
    vals = np.asarray(c.values, np.float32)[sy, sx]
    if product == "irradiance":
        vals = np.concatenate([vals.reshape(fp.height, fp.width, 3),
                               np.asarray(c.valid, np.float32)[sy, sx][:, :, None]], axis=2)
    out[fp.y0:fp.y1, fp.x0:fp.x1] = vals.reshape(fp.height, fp.width, out.shape[2])
    return out
