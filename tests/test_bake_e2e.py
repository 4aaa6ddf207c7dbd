"""`bakefarm bake` end to end with the real C++ worker: determinism, fill, stability."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from testkit import box, ground, merge, write_zone

from bakefarm.cli import main
from bakefarm.slices import read_slice_exr

PRODUCTS = ("irradiance", "ao", "height")


def bake(zone, out, worker, *extra) -> None:
    rc = main(["bake", str(zone), "--tod", "noon", "--out", str(out), "--worker", str(worker),
               "--no-progress", *extra])
    assert rc == 0


def slice_bytes(out) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / "slices").glob("*.exr"))}


@pytest.fixture
def street(tmp_path):
    """A street between two blocks (terrain runs through them), a bridge, and a sign."""
    city = merge(ground(200), box((-12, -1, -12), (-3, 14, 12)), box((3, -1, -10), (11, 7, 2)),
                 box((3, -1, 2), (11, 11, 10)),            # touches the block before it
                 box((-3, 5, -2), (3, 6, 2)))              # a bridge over the street
    sign = box((2.5, 2, 4), (3, 3, 6))
    return write_zone(tmp_path / "street", {"city": city, "sign": (*sign, (0.1, 0.1, 0.1))})


def test_tiles_and_threads_give_identical_slices(street, tmp_path, worker):
    """The same zone as 1, 4 and 16 tiles per level, on 1 and 2 threads: the same bytes."""
    reference = None
    for tile_size, threads in ((32, 1), (16, 2), (8, 2), (8, 1)):
        text = (street / "zone.toml").read_text()
        (street / "zone.toml").write_text(text.replace(
            next(line for line in text.splitlines() if line.startswith("tile_size")), f"tile_size = {tile_size}"))
        out = tmp_path / f"out-{tile_size}-{threads}"
        bake(street, out, worker, "--threads", str(threads))
        got = slice_bytes(out)
        assert len(got) == 3 + 3 + 1
        if reference is None:
            reference = got
        assert got == reference, f"tile_size {tile_size}, threads {threads}"


def test_two_runs_give_identical_files(street, tmp_path, worker):
    bake(street, tmp_path / "a", worker)
    bake(street, tmp_path / "b", worker)
    assert slice_bytes(tmp_path / "a") == slice_bytes(tmp_path / "b")
    assert (tmp_path / "a/manifest.json").read_bytes() == (tmp_path / "b/manifest.json").read_bytes()


def chebyshev_layers(known: np.ndarray) -> np.ndarray:
    """Distance (8-neighbour steps) of every texel to the nearest known texel."""
    dist = np.where(known, 0, -1)
    frontier = known.copy()
    step = 0
    while (dist < 0).any() and frontier.any():
        step += 1
        grown = frontier.copy()
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                grown |= np.roll(np.roll(frontier, dy, 0), dx, 1) & ~_wrap_mask(frontier.shape, dy, dx)
        new = grown & (dist < 0)
        dist[new] = step
        frontier = new
    return dist


def _wrap_mask(shape, dy, dx):
    """Texels that np.roll filled from the opposite border (no wrap-around in a slice)."""
    m = np.zeros(shape, bool)
    if dy > 0:
        m[:dy, :] = True
    if dy < 0:
        m[dy:, :] = True
    if dx > 0:
        m[:, :dx] = True
    if dx < 0:
        m[:, dx:] = True
    return m


def test_fill_never_darker_than_its_valid_neighbourhood(street, tmp_path, worker):
    out = tmp_path / "out"
    bake(street, out, worker)
    checked = 0
    for level in range(3):
        for product in ("irradiance", "ao"):
            s = read_slice_exr(out / "slices" / f"{product}_L{level}.exr")
            values = s.values.astype(np.float64).reshape(s.values.shape[0], s.values.shape[1], -1)
            assert np.isfinite(values).all()
            valid = (s.valid >= 0.05) & (s.valid > 0)
            if valid.all() or not valid.any():
                continue
            dist = chebyshev_layers(valid)
            for y, x in zip(*np.nonzero(~valid), strict=True):
                k = dist[y, x]
                window = (slice(max(0, y - k), y + k + 1), slice(max(0, x - k), x + k + 1))
                sources = values[window][valid[window]]
                lo, hi = sources.min(axis=0), sources.max(axis=0)
                # A filled texel is a convex combination of valid texels within k steps.
                tol = 2e-3 * np.maximum(1.0, np.abs(hi))
                assert (values[y, x] >= lo - tol).all() and (values[y, x] <= hi + tol).all()
                checked += 1
    assert checked > 50  # the blocks really make invalid texels at the low levels


def test_level_entirely_inside_a_building(tmp_path, worker):
    """The lower two slices lie inside one building that covers the zone."""
    zone = write_zone(tmp_path / "inside", {"block": merge(ground(100), box((-40, -1, -40), (40, 6, 40)))},
                      levels=(1.0, 3.0, 9.0))
    out = tmp_path / "out"
    bake(zone, out, worker)
    top = read_slice_exr(out / "slices" / "irradiance_L2.exr")
    assert (top.valid == 1).all() and top.values.min() > 0
    for level in (0, 1):
        s = read_slice_exr(out / "slices" / f"irradiance_L{level}.exr")
        assert (s.valid == 0).all()
        assert np.isfinite(s.values).all()
        assert s.attrs["bakefarm:filled_from_level"] == 2
        assert s.values.min() >= top.values.min() * 0.999


def test_zone_without_geometry(tmp_path, worker):
    zone = write_zone(tmp_path / "empty", {})
    out = tmp_path / "out"
    bake(zone, out, worker)
    for product, level in (("irradiance", 0), ("ao", 2), ("height", 0)):
        s = read_slice_exr(out / "slices" / f"{product}_L{level}.exr")
        assert np.isfinite(s.values).all()
    assert (read_slice_exr(out / "slices" / "ao_L0.exr").values == 1).all()
    assert (read_slice_exr(out / "slices" / "height_L0.exr").values == -10000).all()


def test_degenerate_triangles_bake_cleanly(tmp_path, worker):
    p, i = merge(ground(50), box((-2, 0, -2), (2, 5, 2)))
    p = list(p) + [(1, 1, 1), (1, 1, 1), (2, 2, 2), (0, 0, 0), (1, 0, 0), (2, 0, 0)]
    i = list(i) + [len(p) - 6, len(p) - 5, len(p) - 4, len(p) - 3, len(p) - 2, len(p) - 1]
    zone = write_zone(tmp_path / "degenerate", {"mesh": (p, i)})
    out = tmp_path / "out"
    bake(zone, out, worker)
    for path in (out / "slices").glob("*.exr"):
        assert np.isfinite(read_slice_exr(path).values).all(), path.name


def test_nan_vertex_fails_the_bake_with_one_clear_line(tmp_path, worker):
    p, i = box((0, 0, 0), (1, 1, 1))
    p[3] = (float("nan"), 1.0, 0.0)
    zone = write_zone(tmp_path / "nan", {"broken": (p, i)})
    result = subprocess.run([sys.executable, "-m", "bakefarm.cli", "bake", str(zone), "--tod", "noon",
                             "--out", str(tmp_path / "out"), "--worker", str(worker)],
                            capture_output=True, text=True)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert "broken.glb" in lines[0] and "POSITION" in lines[0]
