"""Region bakes, the maths (bakefarm.farm.region): the footprint against a brute-force sweep of
the real sampler, and the support/exactness rule against full fills of synthetic levels whose
fill reaches far."""

from __future__ import annotations

import numpy as np
import pytest

from bakefarm.farm.region import (
    Rect,
    composite,
    fill_distance,
    footprint,
    inexact_texels,
    lookup_footprint,
    needed_rect,
    region_problem,
    resolve_support,
    support,
    tile_round,
)
from bakefarm.sampler import ZoneTexture
from bakefarm.slices import LevelImage, fill_invalid, fill_level, level_from

# --------------------------------------------------------------------------- footprint


def _probe_texture(bounds, resolution: int, heights) -> tuple[ZoneTexture, list[tuple[int, str, int]]]:
    """A texture whose channels probe columns and rows: channel c is NaN on one column (or one
    row) of one level and 0 elsewhere, so a lookup's channel c is NaN exactly when it touched
    that column (row) -- 0 * NaN is NaN: weight-0 taps count.  A bilinear tap set is a product
    of columns and rows, and x and z range independently over a rectangle, so the touched
    texels are (touched columns) x (touched rows)."""
    n = len(heights)
    sizes = [resolution >> k for k in range(n)]
    index = [(k, axis, i) for k, s in enumerate(sizes) for axis in ("x", "y") for i in range(s)]
    levels = [np.zeros((s, s, len(index)), np.float32) for s in sizes]
    for c, (k, axis, i) in enumerate(index):
        if axis == "x":
            levels[k][:, i, c] = np.nan
        else:
            levels[k][i, :, c] = np.nan
    x0, z0, x1, z1 = bounds
    desc = {"bounds": {"x0": x0, "z0": z0, "x1": x1, "z1": z1}, "levels": list(heights), "num_levels": n}
    return ZoneTexture(levels, desc, [str(c) for c in range(len(index))]), index


def _swept(tex: ZoneTexture, index, region, heights, rng) -> dict[int, set[tuple[int, int]]]:
    """Texels per level that the sampler touched for points of ``region`` at every height."""
    x0, z0, x1, z1 = region
    gx = np.concatenate([np.linspace(x0, x1, 17), rng.uniform(x0, x1, 12), [x0, x1]])
    gz = np.concatenate([np.linspace(z0, z1, 17), rng.uniform(z0, z1, 12), [z0, z1]])
    ys = np.concatenate([np.linspace(heights[0] - 1, heights[-1] + 1, 5), heights])
    xx, zz, yy = np.meshgrid(gx, gz, ys, indexing="ij")
    pts = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)
    values, _ = tex.sample(pts)
    touched = np.isnan(values).any(axis=0)
    cols: dict[int, set[int]] = {k: set() for k in range(len(heights))}
    rows: dict[int, set[int]] = {k: set() for k in range(len(heights))}
    for c in np.flatnonzero(touched):
        k, axis, i = index[c]
        (cols if axis == "x" else rows)[k].add(i)
    return {k: {(x, y) for x in cols[k] for y in rows[k]} for k in cols}


def _cells(r: Rect) -> set[tuple[int, int]]:
    return {(x, y) for y in range(r.y0, r.y1) for x in range(r.x0, r.x1)}


@pytest.mark.parametrize("bounds,resolution", [((-16.0, -16.0, 16.0, 16.0), 16),
                                               ((3.7, -100.2, 515.3, 400.9), 32)])
def test_footprint_is_exactly_what_the_sampler_touches(bounds, resolution):
    heights = [1.0, 3.0, 6.0]
    tex, index = _probe_texture(bounds, resolution, heights)
    rng = np.random.default_rng(11)
    bx0, bz0, bx1, bz1 = bounds
    w, d = bx1 - bx0, bz1 - bz0
    regions = [(bx0, bz0, bx1, bz1),  # the whole zone: every texel
               (bx0, bz0, bx0 + 0.01 * w, bz0 + 0.01 * d),  # a corner: the clamp
               (bx1 - 0.2 * w, bz0 + 0.4 * d, bx1, bz0 + 0.45 * d)]  # on the east edge
    for _ in range(8):
        a, b = np.sort(rng.uniform(bx0, bx1, 2))
        c, e = np.sort(rng.uniform(bz0, bz1, 2))
        regions.append((a, c, b, e))
    # a region whose edges sit exactly on texel centres and texel borders of level 0
    t = w / resolution
    regions.append((bx0 + 3.5 * t, bz0 + 2 * d / resolution, bx0 + 7 * t, bz0 + 9.5 * d / resolution))
    for region in regions:
        swept = _swept(tex, index, region, heights, rng)
        for k in range(len(heights)):
            fp = lookup_footprint(bounds, resolution >> k, region)
            assert _cells(fp) == swept[k], (region, k, fp)
            padded = footprint(bounds, resolution >> k, region)
            assert padded == fp.dilate(1, resolution >> k) and padded.contains(fp)
    whole = lookup_footprint(bounds, resolution, bounds)
    assert whole == Rect.whole(resolution)


def test_region_outside_the_zone_names_its_bounds():
    b = (0.0, 0.0, 512.0, 512.0)
    assert region_problem("downtown", b, (600, 0, 700, 64)) == \
        "region 600,0,700,64 is outside zone downtown's bounds 0,0,512,512"
    assert region_problem("downtown", b, (-10, 0, 64, 64)) == \
        "region -10,0,64,64 reaches outside zone downtown's bounds 0,0,512,512"
    assert region_problem("downtown", b, (0, 0, 512, 512)) is None
    assert region_problem("downtown", b, (10, 10, 74, 74)) is None


def test_support_rounds_out_to_the_tile_grid():
    fp = Rect(9, 17, 12, 18)
    assert support(fp, 64, 16, margin=4) == Rect(0, 0, 16, 32)
    assert support(fp, 64, 16, margin=0) == Rect(0, 16, 16, 32)
    assert tile_round(Rect(60, 60, 64, 64), 64, 16) == Rect(48, 48, 64, 64)
    assert tile_round(Rect(0, 0, 5, 5), 20, 16) == Rect(0, 0, 16, 16)
    assert tile_round(Rect(15, 15, 20, 20), 20, 16) == Rect(0, 0, 20, 20)  # a partial last tile


def test_fill_distance_is_the_fill_pass():
    rng = np.random.default_rng(3)
    for _ in range(5):
        valid = (rng.uniform(size=(23, 17)) > 0.93).astype(np.float32)
        values = rng.uniform(size=(23, 17, 1)).astype(np.float32)
        dist = fill_distance(valid > 0)
        # pass p fills exactly the texels at distance p
        res = fill_invalid(values, valid, 0.05)
        assert res.passes == dist.max()
        for y, x in zip(*np.nonzero(valid > 0), strict=True):
            assert dist[y, x] == 0
        ys, xs = np.nonzero(valid > 0)
        for y in range(23):
            for x in range(17):
                assert dist[y, x] == int(np.min(np.maximum(np.abs(ys - y), np.abs(xs - x))))
    assert (fill_distance(np.zeros((4, 4), bool)) == -1).all()


# --------------------------------------------------------------------------- exactness


def _full(product: str, raw: dict[int, tuple[np.ndarray, np.ndarray]], mvf: float) -> dict[int, np.ndarray]:
    """A full bake's levels: fill every whole level, empty levels from the nearest level with
    values (bakefarm.bake.write_outputs), as the texture holds them (irradiance + A)."""
    imgs, with_values = {}, []
    for k, (values, valid) in raw.items():
        img, res = fill_level(LevelImage(product, k, valid.shape[0], values, valid), mvf)
        imgs[k] = img
        if not res.empty:
            with_values.append(k)
    for k in sorted(imgs):
        if k not in with_values and product != "height":
            src = min(with_values, key=lambda j: (abs(j - k), j)) if with_values else None
            imgs[k] = level_from(imgs[k], imgs[src] if src is not None else None)
    out = {}
    for k, img in imgs.items():
        v = img.values.reshape(img.size, img.size, -1)
        if product == "irradiance":
            v = np.concatenate([v, img.valid[:, :, None]], axis=2)
        out[k] = v.astype(np.float32)
    return out


def _loader(raw, baked: dict[int, Rect] | None = None, calls: list | None = None):
    def load(k, rect):
        if calls is not None:
            calls.append((k, rect))
        if baked is not None and not baked[k].contains(rect):
            return None
        values, valid = raw[k]
        return values[rect.y0:rect.y1, rect.x0:rect.x1], valid[rect.y0:rect.y1, rect.x0:rect.x1]
    return load


def _synthetic(rng, sizes, product="irradiance", holes=()):
    """Raw levels: noisy values, valid fractions in (0, 1], and invalid rectangles ``holes``
    ((level, Rect)); a level listed with Rect.whole has no valid texel at all."""
    c = 3 if product == "irradiance" else 1
    raw = {}
    for k, s in sizes.items():
        values = rng.uniform(0.1, 9.0, size=(s, s, c)).astype(np.float32)
        valid = rng.uniform(0.2, 1.0, size=(s, s)).astype(np.float32)
        valid[rng.uniform(size=(s, s)) < 0.05] = 0.0  # scattered texels inside geometry
        for hk, r in holes:
            if hk == k:
                valid[r.y0:r.y1, r.x0:r.x1] = 0.0
                values[r.y0:r.y1, r.x0:r.x1] = 0.0
        raw[k] = (values, valid)
    return raw


def _region_bake(product, raw, sizes, tile, bounds, region, margin, baked=None):
    fps = {k: footprint(bounds, s, region) for k, s in sizes.items()}
    first = {k: support(fps[k], s, tile, margin) for k, s in sizes.items()}
    res = resolve_support(product, sizes, tile, fps, first, _loader(raw, baked), 0.05)
    return fps, first, res


def _check_exact(product, raw, sizes, fps, res, base):
    full = _full(product, raw, 0.05)
    for k, s in sizes.items():
        out = composite(product, base[k], res.fills[k], fps[k])
        fp = fps[k]
        inside = np.zeros((s, s), bool)
        inside[fp.y0:fp.y1, fp.x0:fp.x1] = True
        # bit for bit: the footprint equals the full bake, everything else the base texture
        assert np.array_equal(out[inside].view(np.uint32), full[k][inside].view(np.uint32)), k
        assert np.array_equal(out[~inside].view(np.uint32), base[k][~inside].view(np.uint32)), k


def test_a_fill_reaching_past_the_support_grows_it_until_exact():
    rng = np.random.default_rng(5)
    sizes = {0: 64, 1: 32, 2: 16}
    bounds = (0.0, 0.0, 64.0, 64.0)
    region = (20.0, 20.0, 28.0, 28.0)
    # a 40-texel building on level 0 that covers the footprint: its middle is ~20 passes deep
    holes = [(0, Rect(6, 6, 46, 46)), (1, Rect(3, 3, 23, 23))]
    raw = _synthetic(rng, sizes, holes=holes)
    base = {k: rng.uniform(size=(s, s, 4)).astype(np.float32) for k, s in sizes.items()}
    fps, first, res = _region_bake("irradiance", raw, sizes, 8, bounds, region, margin=0)
    assert res.complete and res.rounds >= 1
    assert res.supports[0].area > first[0].area  # level 0 had to grow
    # the first support alone is not exact: the check sees it, and its texels do differ
    c0 = resolve_support("irradiance", {0: 64}, 8, {0: fps[0]}, {0: first[0]},
                         _loader(raw, {0: first[0]}), 0.05)
    assert not c0.complete and c0.missing[0].contains(first[0]) and c0.missing[0] != first[0]
    crop = first[0]
    values, valid = raw[0]
    part = fill_invalid(values[crop.y0:crop.y1, crop.x0:crop.x1], valid[crop.y0:crop.y1, crop.x0:crop.x1], 0.05)
    dist = fill_distance(~part.filled)
    bad = inexact_texels(fps[0], crop, dist, 64)
    assert bad > 0
    full = _full("irradiance", raw, 0.05)[0]
    fp = fps[0]
    got = part.values[fp.y0 - crop.y0:fp.y1 - crop.y0, fp.x0 - crop.x0:fp.x1 - crop.x0]
    assert not np.array_equal(got, full[fp.y0:fp.y1, fp.x0:fp.x1, :3])
    assert needed_rect(fp, crop, dist, 64, 8).contains(crop)
    _check_exact("irradiance", raw, sizes, fps, res, base)


def test_missing_tiles_are_asked_for_not_guessed():
    rng = np.random.default_rng(8)
    sizes = {0: 64, 1: 32}
    raw = _synthetic(rng, sizes, holes=[(0, Rect(0, 0, 40, 40))])
    bounds = (0.0, 0.0, 64.0, 64.0)
    region = (10.0, 10.0, 14.0, 14.0)
    fps = {k: footprint(bounds, s, region) for k, s in sizes.items()}
    first = {k: support(fps[k], s, 8, 0) for k, s in sizes.items()}
    res = resolve_support("irradiance", sizes, 8, fps, first, _loader(raw, dict(first)), 0.05)
    assert not res.complete and 0 in res.missing and res.missing[0].contains(first[0])
    assert res.fills == {}
    # with those tiles baked it completes, exactly
    baked = dict(first)
    baked.update(res.missing)
    for _ in range(8):
        res = resolve_support("irradiance", sizes, 8, fps, first, _loader(raw, baked), 0.05)
        if res.complete:
            break
        baked.update(res.missing)
    assert res.complete
    _check_exact("irradiance", raw, sizes, fps, res, {k: np.zeros((s, s, 4), np.float32) for k, s in sizes.items()})


def test_a_level_without_any_valid_texel_makes_every_level_whole():
    rng = np.random.default_rng(9)
    sizes = {0: 32, 1: 16, 2: 8}
    raw = _synthetic(rng, sizes, product="ao", holes=[(0, Rect.whole(32))])  # level 0 all inside ground
    bounds = (-16.0, -16.0, 16.0, 16.0)
    fps, first, res = _region_bake("ao", raw, sizes, 8, bounds, (-2.0, -2.0, 1.0, 1.0), margin=2)
    assert res.complete
    assert all(res.supports[k] == Rect.whole(s) for k, s in sizes.items())
    base = {k: rng.uniform(size=(s, s, 1)).astype(np.float32) for k, s in sizes.items()}
    _check_exact("ao", raw, sizes, fps, res, base)


def test_valid_texels_only_far_away_and_the_height_map():
    rng = np.random.default_rng(12)
    sizes = {0: 64}
    raw = _synthetic(rng, sizes, product="ao", holes=[(0, Rect(0, 0, 60, 64))])  # valid only in 4 columns
    fps, first, res = _region_bake("ao", raw, sizes, 8, (0.0, 0.0, 64.0, 64.0), (2.0, 30.0, 6.0, 34.0), margin=1)
    assert res.complete and res.rounds >= 1 and res.supports[0].x1 == 64
    _check_exact("ao", raw, sizes, fps, res, {0: rng.uniform(size=(64, 64, 1)).astype(np.float32)})
    # height: no fill, no growth, no-hit stays -10000
    hraw = {0: (rng.uniform(0, 20, size=(64, 64, 1)).astype(np.float32), (rng.uniform(size=(64, 64)) > 0.3)
               .astype(np.float32))}
    fps, first, res = _region_bake("height", hraw, sizes, 8, (0.0, 0.0, 64.0, 64.0), (10.0, 10.0, 20.0, 12.0), 0)
    assert res.complete and res.rounds == 0 and res.supports == first
    _check_exact("height", hraw, sizes, fps, res, {0: rng.uniform(size=(64, 64, 1)).astype(np.float32)})
    out = composite("height", np.zeros((64, 64, 1), np.float32), res.fills[0], fps[0])
    fp = fps[0]
    no_hit = hraw[0][1][fp.y0:fp.y1, fp.x0:fp.x1] == 0
    assert no_hit.any() and (out[fp.y0:fp.y1, fp.x0:fp.x1, 0][no_hit] == -10000.0).all()
