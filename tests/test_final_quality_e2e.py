"""The `final` quality's estimator (bakefarm.estimators: adaptive sampling) through `bakefarm bake`
with the real worker: any tiling and thread count give the same bytes, the manifest names the
settings, and the result agrees with the plain path tracer within its noise; the radiance cache
(an option) is deterministic across tiling and threads too."""

from __future__ import annotations

import json

import numpy as np
from testkit import box, ground, merge, write_zone

from bakefarm.cli import main
from bakefarm.slices import read_slice_exr


def _street(tmp_path):
    city = merge(ground(200), box((-12, -1, -12), (-3, 14, 12)), box((3, -1, -10), (11, 7, 2)),
                 box((3, -1, 2), (11, 11, 10)), box((-3, 5, -2), (3, 6, 2)))
    sign = box((2.5, 2, 4), (3, 3, 6))
    return write_zone(tmp_path / "street", {"city": city, "sign": (*sign, (0.1, 0.1, 0.1))})


def _bake(zone, out, worker, *extra):
    assert main(["bake", str(zone), "--tod", "noon", "--out", str(out), "--worker", str(worker),
                 "--no-progress", "--products", "irradiance", *extra]) == 0


def test_final_quality_is_deterministic_across_tiles_and_threads(tmp_path, worker):
    zone = _street(tmp_path)
    ref = None
    for tile_size, threads in ((32, 2), (8, 1)):
        text = (zone / "zone.toml").read_text()
        (zone / "zone.toml").write_text(text.replace(
            next(line for line in text.splitlines() if line.startswith("tile_size")), f"tile_size = {tile_size}"))
        out = tmp_path / f"out-{tile_size}-{threads}"
        _bake(zone, out, worker, "--quality", "final", "--threads", str(threads))
        got = {p.name: p.read_bytes() for p in sorted((out / "slices").glob("*.exr"))}
        if ref is None:
            ref = got
        assert got == ref
    manifest = json.loads((tmp_path / "out-8-1" / "manifest.json").read_text())
    assert manifest["settings"]["target_rel_error"] > 0


def test_cache_estimator_is_deterministic_across_tiles_and_threads(tmp_path, worker):
    zone = _street(tmp_path)
    text = (zone / "zone.toml").read_text()
    ref = None
    for tile_size, threads in ((32, 2), (8, 1)):
        (zone / "zone.toml").write_text(text.replace(
            next(line for line in text.splitlines() if line.startswith("tile_size")), f"tile_size = {tile_size}"))
        import subprocess

        from bakefarm.plan import plan_jobs, write_jobs
        from bakefarm.zones import load_lighting, load_zone

        z = load_zone(zone)
        jobs = plan_jobs(z, load_lighting(z, "noon"), ("irradiance",), "preview", samples=32)
        for j in jobs:
            j["settings"].update({"estimator": "cache", "cache_samples": 4, "target_rel_error": 0.05})
        out = tmp_path / f"cache-{tile_size}-{threads}"
        jp = write_jobs(jobs, out / "jobs.jsonl")
        subprocess.run([str(worker), "bake", "--jobs", str(jp), "--out-dir", str(out), "--threads", str(threads)],
                       check=True, capture_output=True)
        # Stitch to whole levels so that different tilings compare.
        from bakefarm.slices import stitch_level

        got = {}
        for k in range(z.num_levels):
            img = stitch_level("irradiance", k, z.level_size(k),
                               [(j, out / f"{j['job_id']}.exr") for j in jobs if j["level"] == k])
            got[k] = (img.values.tobytes(), img.valid.tobytes())
        if ref is None:
            ref = got
        assert got == ref


def test_final_quality_agrees_with_the_path_tracer(tmp_path, worker):
    zone = _street(tmp_path)
    _bake(zone, tmp_path / "final", worker, "--quality", "final")
    _bake(zone, tmp_path / "path", worker, "--quality", "preview", "--samples", "64")
    for k in range(3):
        f = read_slice_exr(tmp_path / "final" / "slices" / f"irradiance_L{k}.exr")
        p = read_slice_exr(tmp_path / "path" / "slices" / f"irradiance_L{k}.exr")
        fv, pv = f.values[..., 1].astype(float), p.values[..., 1].astype(float)
        m = (f.valid >= 0.5) & (p.valid >= 0.5)
        assert np.isfinite(fv).all()
        rel = abs(fv[m].mean() / pv[m].mean() - 1)
        assert rel < 0.03, f"level {k}: final and path means differ by {100 * rel:.1f} %"
