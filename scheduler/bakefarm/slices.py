"""Stitch per-job tile EXRs into level slices, fill invalid texels, write slices and previews.

See docs/slices.md for the rules.  Everything here is plain numpy in a fixed
order of operations (no threads), so the same tiles give the same bytes, and
since the fill runs on the whole stitched level it cannot depend on where the
tiles were cut.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import OpenImageIO as oiio

__all__ = [
    "SliceError",
    "VALUE_CHANNELS",
    "STAT_CHANNELS",
    "HEIGHT_NO_HIT",
    "LevelImage",
    "FillResult",
    "read_exr",
    "stitch_level",
    "fill_invalid",
    "fill_level",
    "resample",
    "level_from",
    "slice_attributes",
    "write_slice_exr",
    "read_slice_exr",
    "tonemap_preview",
    "write_preview_png",
]

VALUE_CHANNELS: dict[str, tuple[str, ...]] = {
    "irradiance": ("R", "G", "B"),
    "ao": ("Y",),
    "height": ("Y",),
}
STAT_CHANNELS: dict[str, tuple[str, ...]] = {  # se.*: standard error of the texel mean (docs/job-format.md)
    "irradiance": ("n", "var.R", "var.G", "var.B", "se.R", "se.G", "se.B"),
    "ao": ("n", "var.Y", "se.Y"),
    "height": (),
}
HEIGHT_NO_HIT = -10000.0
FILLED_WEIGHT = 1.0  # weight of an already-filled neighbour (valid ones weigh their valid fraction)
PREVIEW_MIN_SIZE = 256  # previews of smaller levels are enlarged (nearest neighbour) to this
PREVIEW_KEY = 0.18  # exposure: the log-average luminance maps to this before Reinhard

_NEIGHBOURS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


class SliceError(Exception):
    """A tile result is missing, malformed or does not fit its job."""


@dataclass
class LevelImage:
    """One (product, level) of a zone, ``size`` x ``size`` texels, row 0 at z0.

    ``values`` holds the product's value channels (R,G,B or Y) as float32
    (size, size, C); ``valid`` the valid fraction; ``stats`` the statistics
    channels carried through from the tiles; ``filled`` marks texels whose
    value was produced by the fill.
    """

    product: str
    level: int
    size: int
    values: np.ndarray
    valid: np.ndarray
    stats: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)
    filled: np.ndarray | None = None
    source_level: int | None = None  # set when the whole level came from another level

    @property
    def channel_names(self) -> tuple[str, ...]:
        return VALUE_CHANNELS[self.product]

    def has_values(self, min_valid_fraction: float) -> bool:
        return bool(_valid_mask(self.values, self.valid, min_valid_fraction).any())


@dataclass
class FillResult:
    values: np.ndarray  # float32 (H, W, C)
    filled: np.ndarray  # bool (H, W): texels whose value came from the fill
    passes: int
    empty: bool  # no valid texel at all (values are all 0)


# --------------------------------------------------------------------------- reading


def _attr_value(a) -> Any:
    v = a.value
    if isinstance(v, tuple):
        return list(v)
    return v


def read_exr(path: Path | str) -> tuple[dict[str, np.ndarray], dict[str, Any], tuple[int, int]]:
    """Read an EXR: ``({channel: float32 (h, w)}, {attribute: value}, (width, height))``."""
    path = Path(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise SliceError(f"{path}: cannot open: {oiio.geterror().strip() or 'unknown error'}")
    try:
        spec = inp.spec()
        if spec.depth > 1 or spec.x != 0 or spec.y != 0:
            raise SliceError(f"{path}: unexpected data window / depth")
        pixels = inp.read_image(0, 0, 0, spec.nchannels, oiio.FLOAT)
        if pixels is None:
            raise SliceError(f"{path}: cannot read pixels: {inp.geterror().strip()}")
        pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
        chans = {name: np.ascontiguousarray(pixels[:, :, i]) for i, name in enumerate(spec.channelnames)}
        attrs = {a.name: _attr_value(a) for a in spec.extra_attribs}
        return chans, attrs, (spec.width, spec.height)
    finally:
        inp.close()


def stitch_level(
    product: str,
    level: int,
    size: int,
    tiles: Iterable[tuple[Mapping[str, Any], Path | str]],
) -> LevelImage:
    """Assemble a full level from ``(tile_or_job, exr_path)`` pairs.

    ``tile_or_job`` is a job dict (its ``tile`` is used) or a tile dict
    ``{"x", "y", "width", "height"}``.  The tiles must cover the level exactly
    once.  Tile header attributes (samples, seed, baker_version) are checked
    for consistency and returned in ``attrs``.
    """
    if product not in VALUE_CHANNELS:
        raise ValueError(f"unknown product {product!r}")
    names = VALUE_CHANNELS[product]
    stat_names = STAT_CHANNELS[product]
    values = np.zeros((size, size, len(names)), np.float32)
    valid = np.zeros((size, size), np.float32)
    stats = {s: np.zeros((size, size), np.float32) for s in stat_names}
    cover = np.zeros((size, size), np.int32)
    attrs: dict[str, Any] = {}
    for job, path in tiles:
        path = Path(path)
        t = job.get("tile", job)
        x, y, w, h = int(t["x"]), int(t["y"]), int(t["width"]), int(t["height"])
        if x < 0 or y < 0 or w < 1 or h < 1 or x + w > size or y + h > size:
            raise SliceError(f"{path}: tile {(x, y, w, h)} does not fit level {level} of {size}x{size}")
        if not path.is_file():
            raise SliceError(f"{path}: tile result missing")
        chans, tattrs, (tw, th) = read_exr(path)
        if (tw, th) != (w, h):
            raise SliceError(f"{path}: is {tw}x{th}, the job's tile is {w}x{h}")
        for key, want in (("bakefarm:product", product), ("bakefarm:level", level)):
            if key in tattrs and tattrs[key] != want:
                raise SliceError(f"{path}: header {key} = {tattrs[key]!r}, expected {want!r}")
        for c in names + ("valid",) + stat_names:
            if c not in chans and not c.startswith("se."):  # se.*: tiles of older bakers have none (0)
                raise SliceError(f"{path}: channel {c!r} missing (has {', '.join(sorted(chans))})")
        for key in ("bakefarm:samples", "bakefarm:seed", "bakefarm:baker_version"):
            if key in tattrs:
                short = key.split(":", 1)[1]
                if short in attrs and attrs[short] != tattrs[key]:
                    raise SliceError(f"{path}: header {key} = {tattrs[key]!r} differs from other "
                                     f"tiles of the level ({attrs[short]!r})")
                attrs[short] = tattrs[key]
        sl = (slice(y, y + h), slice(x, x + w))
        for i, c in enumerate(names):
            values[sl + (i,)] = chans[c]
        valid[sl] = chans["valid"]
        for s in stat_names:
            if s in chans:
                stats[s][sl] = chans[s]
        cover[sl] += 1
    if (cover != 1).any():
        missing = int((cover == 0).sum())
        twice = int((cover > 1).sum())
        raise SliceError(f"{product} level {level}: tiles leave {missing} texels uncovered and "
                         f"cover {twice} more than once")
    return LevelImage(product, level, size, values, valid, stats, attrs)


# --------------------------------------------------------------------------- fill


def _valid_mask(values: np.ndarray, valid: np.ndarray, min_valid_fraction: float) -> np.ndarray:
    v = np.asarray(values)
    if v.ndim == 2:
        v = v[:, :, None]
    finite = np.isfinite(v).all(axis=2)
    valid = np.asarray(valid)
    return (valid >= min_valid_fraction) & (valid > 0) & np.isfinite(valid) & finite


def fill_invalid(values: np.ndarray, valid: np.ndarray, min_valid_fraction: float) -> FillResult:
    """Fill texels with too few valid samples from their neighbours (docs/slices.md).

    A texel is valid when its valid fraction is > 0 and >= ``min_valid_fraction``
    and its values are finite.  Each pass, every invalid texel with at least one
    known (valid or already filled) 8-neighbour becomes the weighted mean of its
    known neighbours -- weight = valid fraction for valid texels, 1 for filled
    ones -- using only values known before the pass.  Passes repeat until every
    texel is known.  If no texel is valid the result is all zeros, ``empty``.
    """
    v = np.asarray(values, dtype=np.float64)
    squeeze = v.ndim == 2
    if squeeze:
        v = v[:, :, None]
    H, W, C = v.shape
    valid = np.asarray(valid, dtype=np.float64)
    if valid.shape != (H, W):
        raise ValueError(f"valid has shape {valid.shape}, values {v.shape}")
    ok = _valid_mask(v, valid, min_valid_fraction)
    out = np.where(ok[:, :, None], v, 0.0)
    if ok.all() or not ok.any():
        res = out.astype(np.float32)
        return FillResult(res[:, :, 0] if squeeze else res, ~ok, 0, not ok.any())

    Hp, Wp = H + 2, W + 2
    known = np.zeros((Hp, Wp), bool)
    known[1:-1, 1:-1] = ok
    inside = np.zeros((Hp, Wp), bool)
    inside[1:-1, 1:-1] = True
    weight = np.zeros((Hp, Wp), np.float64)
    weight[1:-1, 1:-1] = np.where(ok, valid, 0.0)
    val = np.zeros((Hp, Wp, C), np.float64)
    val[1:-1, 1:-1] = out

    # first frontier: invalid texels next to a valid one
    near = np.zeros((H, W), bool)
    for dy, dx in _NEIGHBOURS:
        near |= known[1 + dy:H + 1 + dy, 1 + dx:W + 1 + dx]
    front2d = np.zeros((Hp, Wp), bool)
    front2d[1:-1, 1:-1] = near & ~ok

    known = known.ravel()
    inside = inside.ravel()
    weight = weight.ravel()
    val = val.reshape(Hp * Wp, C)
    offsets = np.array([dy * Wp + dx for dy, dx in _NEIGHBOURS], dtype=np.int64)
    frontier = np.flatnonzero(front2d.ravel())
    passes = 0
    while frontier.size:
        passes += 1
        acc = np.zeros((frontier.size, C), np.float64)
        wsum = np.zeros(frontier.size, np.float64)
        for off in offsets:  # fixed order: deterministic sums
            nb = frontier + off
            w = np.where(known[nb], weight[nb], 0.0)
            acc += w[:, None] * val[nb]
            wsum += w
        val[frontier] = acc / wsum[:, None]
        known[frontier] = True
        weight[frontier] = FILLED_WEIGHT
        cand = (frontier[:, None] + offsets[None, :]).ravel()
        cand = cand[inside[cand] & ~known[cand]]
        frontier = np.unique(cand)

    res = val.reshape(Hp, Wp, C)[1:-1, 1:-1].astype(np.float32)
    return FillResult(res[:, :, 0] if squeeze else res, ~ok, passes, False)


def fill_level(img: LevelImage, min_valid_fraction: float) -> tuple[LevelImage, FillResult]:
    """Fill one stitched level.  ``height`` is not filled: texels without a hit keep
    ``HEIGHT_NO_HIT`` (no geometry above them is a meaningful answer)."""
    if img.product == "height":
        no_hit = ~(img.valid > 0)
        values = img.values.copy()
        values[no_hit] = HEIGHT_NO_HIT
        res = FillResult(values, np.zeros(no_hit.shape, bool), 0, bool(no_hit.all()))
        return replace(img, values=values, filled=res.filled), res
    res = fill_invalid(img.values, img.valid, min_valid_fraction)
    return replace(img, values=res.values, filled=res.filled), res


def resample(values: np.ndarray, size: int) -> np.ndarray:
    """Resize a square power-of-two level to ``size``: box mean down, nearest neighbour up."""
    v = np.asarray(values, dtype=np.float32)
    s = v.shape[0]
    if s == size:
        return v.copy()
    if s > size:
        f = s // size
        if f * size != s:
            raise ValueError(f"cannot resample {s} to {size}")
        shape = (size, f, size, f) + v.shape[2:]
        return v.astype(np.float64).reshape(shape).mean(axis=(1, 3)).astype(np.float32)
    f = size // s
    if f * s != size:
        raise ValueError(f"cannot resample {s} to {size}")
    return np.repeat(np.repeat(v, f, axis=0), f, axis=1)


def level_from(target: LevelImage, source: LevelImage | None) -> LevelImage:
    """Replace the values of an all-invalid level by another level's (resampled) values,
    or by zeros if ``source`` is None.  Valid fractions and stats stay the target's."""
    if source is None:
        values = np.zeros_like(target.values)
        src = None
    else:
        values = resample(source.values, target.size)
        src = source.level
    return replace(target, values=values, filled=np.ones((target.size, target.size), bool),
                   source_level=src)


# --------------------------------------------------------------------------- writing


def _set_attr(spec: oiio.ImageSpec, name: str, value: Any) -> None:
    if isinstance(value, bool):
        spec.attribute(name, int(value))
    elif isinstance(value, int):
        if -(1 << 31) <= value < (1 << 31):
            spec.attribute(name, value)
        else:
            spec.attribute(name, str(value))
    elif isinstance(value, float):
        spec.attribute(name, value)
    elif isinstance(value, str):
        spec.attribute(name, value)
    elif isinstance(value, (list, tuple)) and value and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
        if all(isinstance(x, int) for x in value):
            spec.attribute(name, oiio.TypeDesc(f"int[{len(value)}]"), tuple(int(x) for x in value))
        else:
            spec.attribute(name, oiio.TypeDesc(f"float[{len(value)}]"), tuple(float(x) for x in value))
    else:
        spec.attribute(name, str(value))


def slice_attributes(
    zone,
    img: LevelImage,
    *,
    samples: int | None = None,
    seed: int | None = None,
    baker_version: str | None = None,
    tod: str | None = None,
    min_valid_fraction: float | None = None,
) -> dict[str, Any]:
    """Header attributes of a level slice (``bakefarm:*``)."""
    a: dict[str, Any] = {
        "bakefarm:zone": zone.name,
        "bakefarm:product": img.product,
        "bakefarm:level": img.level,
        "bakefarm:height": float(zone.levels[img.level]),
        "bakefarm:levels": [float(h) for h in zone.levels],
        "bakefarm:resolution": zone.resolution,
        "bakefarm:bounds": [zone.bounds.x0, zone.bounds.z0, zone.bounds.x1, zone.bounds.z1],
    }
    if tod is not None and img.product == "irradiance":
        a["bakefarm:tod"] = tod
    samples = img.attrs.get("samples", samples) if samples is None else samples
    seed = img.attrs.get("seed", seed) if seed is None else seed
    baker_version = img.attrs.get("baker_version", baker_version) if baker_version is None else baker_version
    if samples is not None:
        a["bakefarm:samples"] = int(samples)
    if seed is not None:
        a["bakefarm:seed"] = str(seed)  # a string, as in the tiles: seeds are 64-bit
    if baker_version is not None:
        a["bakefarm:baker_version"] = str(baker_version)
    if min_valid_fraction is not None and img.product != "height":
        a["bakefarm:min_valid_fraction"] = float(min_valid_fraction)
    if img.filled is not None:
        a["bakefarm:filled_texels"] = int(np.count_nonzero(img.filled))
    if img.source_level is not None:
        a["bakefarm:filled_from_level"] = int(img.source_level)
    return a


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")


def _write_atomic(path: Path, spec: oiio.ImageSpec, pixels: np.ndarray) -> Path:
    """Write one image through a temporary file and a rename: a crash never leaves half a file."""
    tmp = _tmp_path(path)
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise SliceError(f"{path}: cannot create an image writer: {oiio.geterror()}")
    try:
        if not out.open(str(tmp), spec):
            raise SliceError(f"{path}: cannot open for writing: {out.geterror()}")
        if not out.write_image(pixels):
            raise SliceError(f"{path}: write failed: {out.geterror()}")
    finally:
        out.close()
    os.replace(tmp, path)
    return path


def write_slice_exr(path: Path | str, img: LevelImage, attrs: Mapping[str, Any] | None = None) -> Path:
    """Write one level slice: scanline, ZIP, no timestamp; half values (float for height),
    half ``valid``, float statistics."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(img.channel_names)
    value_type = oiio.FLOAT if img.product == "height" else oiio.HALF
    formats = [value_type] * len(names)
    planes = [img.values[:, :, i] if img.values.ndim == 3 else img.values for i in range(len(names))]
    names.append("valid")
    formats.append(oiio.HALF)
    planes.append(img.valid)
    for s in STAT_CHANNELS[img.product]:
        names.append(s)
        formats.append(oiio.FLOAT)
        planes.append(img.stats.get(s, np.zeros((img.size, img.size), np.float32)))
    data = np.ascontiguousarray(np.stack([np.asarray(p, np.float32) for p in planes], axis=2))

    spec = oiio.ImageSpec(img.size, img.size, len(names), oiio.FLOAT)
    spec.channelnames = tuple(names)
    spec.channelformats = tuple(oiio.TypeDesc(f) for f in formats)
    spec.attribute("compression", "zip")
    spec.attribute("openexr:lineOrder", "increasingY")
    spec.attribute("DateTime", "")  # suppress OIIO's automatic timestamp
    for k, v in sorted((attrs or {}).items()):
        _set_attr(spec, k, v)
    return _write_atomic(path, spec, data)


def read_slice_exr(path: Path | str) -> LevelImage:
    """Read a slice written by :func:`write_slice_exr` back into a LevelImage."""
    chans, attrs, (w, h) = read_exr(path)
    product = attrs.get("bakefarm:product")
    if product not in VALUE_CHANNELS:
        raise SliceError(f"{path}: not a bakefarm slice (bakefarm:product = {product!r})")
    values = np.stack([chans[c] for c in VALUE_CHANNELS[product]], axis=2)
    stats = {s: chans[s] for s in STAT_CHANNELS[product] if s in chans}
    return LevelImage(product, int(attrs.get("bakefarm:level", 0)), w, values,
                      chans.get("valid", np.ones((h, w), np.float32)), stats, attrs)


# --------------------------------------------------------------------------- previews


def _srgb_encode(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def tonemap_preview(img: LevelImage, exposure: float | None = None) -> np.ndarray:
    """8-bit preview pixels (rows from z0, i.e. north up; columns from x0, west left).

    irradiance: exposure (log-average luminance -> ``PREVIEW_KEY``, or the given
    ``exposure`` multiplier), Reinhard on luminance, sRGB encode.  ao: linear
    grey.  height: hit texels normalised to 0.1..1, no hit black.
    """
    v = np.asarray(img.values, dtype=np.float64)
    if v.ndim == 2:
        v = v[:, :, None]
    if img.product == "irradiance":
        rgb = np.where(np.isfinite(v), np.maximum(v, 0.0), 0.0)
        lum = 0.2126 * rgb[:, :, 0] + 0.7152 * rgb[:, :, 1] + 0.0722 * rgb[:, :, 2]
        if exposure is None:
            pos = lum[lum > 0]
            exposure = PREVIEW_KEY / math.exp(float(np.mean(np.log(pos)))) if pos.size else 1.0
        scaled = rgb * exposure
        ls = lum * exposure
        k = np.where(ls > 0, 1.0 / (1.0 + ls), 1.0)
        out = _srgb_encode(scaled * k[:, :, None])
    elif img.product == "ao":
        out = np.clip(np.where(np.isfinite(v), v, 0.0), 0.0, 1.0)
    else:
        y = v[:, :, 0]
        hit = (np.asarray(img.valid) > 0) & (y > HEIGHT_NO_HIT * 0.5) & np.isfinite(y)
        out = np.zeros_like(y)
        if hit.any():
            lo, hi = float(y[hit].min()), float(y[hit].max())
            span = hi - lo
            out[hit] = 1.0 if span <= 0 else 0.1 + 0.9 * (y[hit] - lo) / span
        out = out[:, :, None]
    pix = np.floor(out * 255.0 + 0.5).astype(np.uint8)
    f = max(1, PREVIEW_MIN_SIZE // img.size)
    if f > 1:
        pix = np.repeat(np.repeat(pix, f, axis=0), f, axis=1)
    return np.ascontiguousarray(pix)


def write_preview_png(path: Path | str, img: LevelImage, exposure: float | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pix = tonemap_preview(img, exposure)
    h, w, c = pix.shape
    spec = oiio.ImageSpec(w, h, c, oiio.UINT8)
    spec.attribute("DateTime", "")
    return _write_atomic(path, spec, pix)
