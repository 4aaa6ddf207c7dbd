"""slices.py: stitching, fill rule, tiling independence, deterministic EXR/PNG output."""

from __future__ import annotations

import hashlib

import numpy as np
import OpenImageIO as oiio
import pytest
import zonekit

from bakefarm.plan import tiles_for
from bakefarm.slices import (
    HEIGHT_NO_HIT,
    LevelImage,
    SliceError,
    fill_invalid,
    fill_level,
    level_from,
    read_exr,
    read_slice_exr,
    resample,
    stitch_level,
    tonemap_preview,
    write_preview_png,
    write_slice_exr,
)

_NB = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def _digest(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


# --------------------------------------------------------------------------- fill rule


def test_fill_weighted_average_of_valid_neighbours():
    values = np.array([[[2.0], [0.0], [0.0]]])
    valid = np.array([[1.0, 0.0, 0.5]])
    res = fill_invalid(values, valid, 0.05)
    assert res.values[0, 1, 0] == pytest.approx((2.0 * 1.0 + 0.0 * 0.5) / 1.5)
    assert res.values[0, 0, 0] == 2.0 and res.values[0, 2, 0] == 0.0
    assert res.filled.tolist() == [[False, True, False]]
    assert res.passes == 1 and not res.empty


def test_fill_propagates_over_passes():
    values = np.zeros((1, 6, 1))
    values[0, 0, 0] = 5.0
    valid = np.zeros((1, 6))
    valid[0, 0] = 0.3
    res = fill_invalid(values, valid, 0.05)
    assert res.values[0, :, 0].tolist() == [5.0] * 6
    assert res.passes == 5


def test_fill_threshold_and_nan_are_invalid():
    values = np.array([[1.0, 7.0, np.nan, 1.0]])
    valid = np.array([[1.0, 0.04, 1.0, 1.0]])  # 0.04 < min_valid_fraction 0.05
    res = fill_invalid(values, valid, 0.05)
    assert res.values.tolist() == [[1.0, 1.0, 1.0, 1.0]]
    assert res.filled.tolist() == [[False, True, True, False]]
    # with threshold 0 only valid == 0 texels are invalid
    res0 = fill_invalid(values, valid, 0.0)
    assert res0.values[0, 1] == pytest.approx(7.0, rel=1e-6)


def test_fill_no_black_bleeding_through_walls():
    """A wall (valid = 0, value 0 = black) inside bright open space ends up bright."""
    v = np.full((16, 16, 3), 4.0)
    valid = np.ones((16, 16))
    v[:, 7:9] = 0.0
    valid[:, 7:9] = 0.0
    res = fill_invalid(v, valid, 0.05)
    np.testing.assert_array_equal(res.values, np.full((16, 16, 3), 4.0, np.float32))


def test_fill_never_darker_than_valid_neighbourhood():
    rng = np.random.default_rng(3)
    H = W = 40
    values = rng.random((H, W, 3)) * 10
    valid = rng.random((H, W))
    valid[valid < 0.4] = 0.0
    valid[10:25, 5:30] = 0.0  # a large building
    mvf = 0.05
    res = fill_invalid(values, valid, mvf)
    ok = (valid >= mvf) & (valid > 0)
    out = res.values.astype(np.float64)
    assert np.isfinite(out).all()
    np.testing.assert_array_equal(out[ok], values[ok].astype(np.float32))
    lo, hi = values[ok].min(axis=0), values[ok].max(axis=0)
    assert (out >= lo - 1e-5).all() and (out <= hi + 1e-5).all()
    # first-ring texels: within the min/max of their own valid 8-neighbourhood
    for y in range(H):
        for x in range(W):
            if ok[y, x]:
                continue
            nb = [(y + dy, x + dx) for dy, dx in _NB if 0 <= y + dy < H and 0 <= x + dx < W and ok[y + dy, x + dx]]
            if nb:
                vals = np.array([values[p] for p in nb])
                assert (out[y, x] >= vals.min(axis=0) - 1e-5).all()
                assert (out[y, x] <= vals.max(axis=0) + 1e-5).all()


def test_fill_all_invalid_is_empty():
    res = fill_invalid(np.ones((4, 4, 1)), np.zeros((4, 4)), 0.05)
    assert res.empty and (res.values == 0).all() and res.filled.all()


def test_fill_is_deterministic_and_2d_ok():
    rng = np.random.default_rng(1)
    v = rng.random((33, 33))
    valid = (rng.random((33, 33)) > 0.7).astype(float)
    a = fill_invalid(v, valid, 0.05).values
    b = fill_invalid(v.copy(), valid.copy(), 0.05).values
    assert a.shape == (33, 33) and a.tobytes() == b.tobytes()


def test_height_is_not_filled():
    y = np.array([[[5.0], [HEIGHT_NO_HIT]]], np.float32)
    img = LevelImage("height", 0, 2, y, np.array([[1.0, 0.0]], np.float32))
    out, res = fill_level(img, 0.05)
    assert out.values[0, 1, 0] == HEIGHT_NO_HIT and out.values[0, 0, 0] == 5.0


def test_resample_and_level_from():
    v = np.arange(16, dtype=np.float32).reshape(4, 4, 1)
    down = resample(v, 2)
    assert down[:, :, 0].tolist() == [[2.5, 4.5], [10.5, 12.5]]
    up = resample(down, 4)
    assert up[:, :, 0].tolist()[0] == [2.5, 2.5, 4.5, 4.5]
    src = LevelImage("ao", 0, 4, v, np.ones((4, 4), np.float32))
    tgt = LevelImage("ao", 1, 2, np.zeros((2, 2, 1), np.float32), np.zeros((2, 2), np.float32))
    got = level_from(tgt, src)
    assert got.source_level == 0 and got.values.tolist() == down.tolist() and got.filled.all()
    assert (level_from(tgt, None).values == 0).all()


# --------------------------------------------------------------------------- stitching


def _tiles(tmp, product, level, size, chans, tile_size, attrs=None):
    out = []
    for t in tiles_for(size, tile_size):
        p = tmp / f"{product}-L{level}-{t['tx']}_{t['ty']}-{tile_size}.exr"
        zonekit.write_tile_exr(p, product, level, chans, t, attrs)
        out.append(({"tile": t}, p))
    return out


class _Zone:  # the parts of a Zone that slice_attributes needs
    name = "harbour"
    levels = (1.0, 3.0, 6.0)
    resolution = 64

    class bounds:
        x0, z0, x1, z1 = -16.0, -16.0, 16.0, 16.0


@pytest.mark.parametrize("product", ["irradiance", "ao", "height"])
def test_tiling_independence(tmp_path, product):
    """Stitching a level from 1, 4 and 16 tiles gives byte-identical slices."""
    from bakefarm.slices import slice_attributes

    size = 64
    chans = zonekit.synthetic_level(product, 0, size, seed=5)
    attrs = {"bakefarm:samples": 16, "bakefarm:seed": 7, "bakefarm:baker_version": "test-1"}
    digests = set()
    for tile_size in (64, 32, 16):  # 1, 4, 16 tiles
        tiles = _tiles(tmp_path, product, 0, size, chans, tile_size, attrs)
        assert len(tiles) == (size // tile_size) ** 2
        img = stitch_level(product, 0, size, tiles)
        filled, _ = fill_level(img, 0.05)
        out = tmp_path / f"slice-{product}-{tile_size}.exr"
        write_slice_exr(out, filled, slice_attributes(_Zone, filled, min_valid_fraction=0.05))
        digests.add(_digest(out))
    assert len(digests) == 1


def test_stitch_places_tiles_and_keeps_stats(tmp_path):
    size = 32
    chans = zonekit.synthetic_level("irradiance", 1, size)
    img = stitch_level("irradiance", 1, size, _tiles(tmp_path, "irradiance", 1, size, chans, 8))
    half = lambda a: a.astype(np.float16).astype(np.float32)  # noqa: E731
    np.testing.assert_array_equal(img.values[:, :, 0], half(chans["R"]))
    np.testing.assert_array_equal(img.values[:, :, 2], half(chans["B"]))
    np.testing.assert_array_equal(img.valid, half(chans["valid"]))
    np.testing.assert_array_equal(img.stats["n"], chans["n"])
    np.testing.assert_array_equal(img.stats["var.G"], chans["var.G"])


def test_stitch_errors(tmp_path):
    size = 16
    chans = zonekit.synthetic_level("ao", 0, size)
    tiles = _tiles(tmp_path, "ao", 0, size, chans, 8)
    with pytest.raises(SliceError, match="uncovered"):
        stitch_level("ao", 0, size, tiles[:3])
    with pytest.raises(SliceError, match="more than once"):
        stitch_level("ao", 0, size, tiles + tiles[:1])
    with pytest.raises(SliceError, match="missing"):
        stitch_level("ao", 0, size, [(tiles[0][0], tmp_path / "nope.exr")] + tiles[1:])
    with pytest.raises(SliceError, match="the job's tile is 16x16"):
        stitch_level("ao", 0, size, [({"tile": {"x": 0, "y": 0, "width": 16, "height": 16}}, tiles[0][1])])
    with pytest.raises(SliceError, match="bakefarm:product"):
        stitch_level("irradiance", 0, size, tiles)
    plain = tmp_path / "plain.exr"
    zonekit.write_exr(plain, np.zeros((16, 16, 3), np.float32))
    with pytest.raises(SliceError, match="channel 'Y' missing"):
        stitch_level("ao", 0, size, [({"x": 0, "y": 0, "width": 16, "height": 16}, plain)])
    with pytest.raises(SliceError, match="bakefarm:level"):
        stitch_level("ao", 1, size, tiles)


def test_stitch_rejects_inconsistent_versions(tmp_path):
    size = 16
    chans = zonekit.synthetic_level("ao", 0, size)
    tiles = []
    for i, t in enumerate(tiles_for(size, 8)):
        p = tmp_path / f"t{i}.exr"
        zonekit.write_tile_exr(p, "ao", 0, chans, t, {"bakefarm:baker_version": f"v{i % 2}"})
        tiles.append((t, p))
    with pytest.raises(SliceError, match="differs"):
        stitch_level("ao", 0, size, tiles)


# --------------------------------------------------------------------------- writing


def _level(product="irradiance", size=16, seed=0):
    chans = zonekit.synthetic_level(product, 0, size, seed)
    names = {"irradiance": ["R", "G", "B"], "ao": ["Y"], "height": ["Y"]}[product]
    stats = {k: v for k, v in chans.items() if k.startswith("var.") or k == "n"}
    img = LevelImage(product, 0, size, np.stack([chans[c] for c in names], axis=2), chans["valid"], stats)
    return fill_level(img, 0.05)[0]


def test_slice_exr_deterministic_and_no_timestamp(tmp_path):
    img = _level()
    attrs = {"bakefarm:zone": "harbour", "bakefarm:level": 0, "bakefarm:height": 1.0,
             "bakefarm:product": "irradiance", "bakefarm:samples": 16, "bakefarm:seed": 7,
             "bakefarm:baker_version": "1.0"}
    a = write_slice_exr(tmp_path / "a.exr", img, attrs)
    b = write_slice_exr(tmp_path / "b.exr", img, dict(reversed(list(attrs.items()))))
    assert a.read_bytes() == b.read_bytes()
    _, hdr, _ = read_exr(a)
    assert "DateTime" not in hdr
    assert hdr["compression"] == "zip"
    assert b"capDate" not in a.read_bytes()


def test_slice_exr_channels_and_header(tmp_path):
    from bakefarm.slices import slice_attributes

    for product in ("irradiance", "ao", "height"):
        img = _level(product)
        attrs = slice_attributes(_Zone, img, samples=16, seed=7, baker_version="9.9", tod="noon",
                                 min_valid_fraction=0.05)
        p = write_slice_exr(tmp_path / f"{product}.exr", img, attrs)
        inp = oiio.ImageInput.open(str(p))
        spec = inp.spec()
        types = dict(zip(spec.channelnames, [str(f) for f in spec.channelformats], strict=False))
        assert spec.tile_width == 0  # scanline
        inp.close()
        if product == "irradiance":
            assert types == {"R": "half", "G": "half", "B": "half", "valid": "half", "n": "float",
                             "var.R": "float", "var.G": "float", "var.B": "float",
                             "se.R": "float", "se.G": "float", "se.B": "float"}
        elif product == "ao":
            assert types == {"Y": "half", "valid": "half", "n": "float", "var.Y": "float", "se.Y": "float"}
        else:
            assert types == {"Y": "float", "valid": "half"}
        back = read_slice_exr(p)
        assert back.attrs["bakefarm:zone"] == "harbour"
        assert back.attrs["bakefarm:product"] == product
        assert back.attrs["bakefarm:level"] == 0
        assert back.attrs["bakefarm:height"] == 1.0
        assert back.attrs["bakefarm:samples"] == 16
        assert back.attrs["bakefarm:seed"] == "7"
        assert back.attrs["bakefarm:baker_version"] == "9.9"
        assert back.attrs["bakefarm:levels"] == [1.0, 3.0, 6.0]
        assert ("bakefarm:tod" in back.attrs) == (product == "irradiance")
        if product == "height":
            np.testing.assert_array_equal(back.values, img.values)


def test_previews(tmp_path):
    for product in ("irradiance", "ao", "height"):
        img = _level(product, size=16)
        a = write_preview_png(tmp_path / f"{product}_a.png", img)
        b = write_preview_png(tmp_path / f"{product}_b.png", img)
        assert a.read_bytes() == b.read_bytes()
        inp = oiio.ImageInput.open(str(a))
        spec = inp.spec()
        assert (spec.width, spec.height) == (256, 256)  # small levels are enlarged
        assert spec.nchannels == (3 if product == "irradiance" else 1)
        inp.close()
    # uniform irradiance maps its log-average to a mid grey, whatever the absolute level
    flat = LevelImage("irradiance", 0, 8, np.full((8, 8, 3), 123.0, np.float32), np.ones((8, 8), np.float32))
    pix = tonemap_preview(flat)
    assert 90 < int(pix[0, 0, 0]) < 130 and (pix == pix[0, 0, 0]).all()
