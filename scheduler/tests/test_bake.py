"""bake.py + cli.py with a fake bakefarm-worker (a Python script speaking the same protocol),
plus one smoke test with the real C++ worker when it is built."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import zonekit

from bakefarm.bake import BakeError, find_worker, repo_root
from bakefarm.cli import main
from bakefarm.slices import read_slice_exr, resample


@pytest.fixture
def zone_dir(tmp_path):
    return zonekit.make_zone(tmp_path / "assets")


@pytest.fixture
def fake_worker(tmp_path):
    return zonekit.make_fake_worker(tmp_path)


def _bake(zone_dir, out, worker, *extra):
    return main(["bake", str(zone_dir), "--tod", "noon", "--out", str(out), "--worker", str(worker),
                 "--threads", "1", *extra])


def test_bake_writes_everything_with_fake_worker(zone_dir, fake_worker, tmp_path, capsys):
    out = tmp_path / "out"
    assert _bake(zone_dir, out, fake_worker) == 0, capsys.readouterr().err
    jobs = [json.loads(line) for line in (out / "jobs" / "jobs.jsonl").read_text().splitlines()]
    assert len(jobs) == 16
    for j in jobs:
        assert (out / "tiles" / f"{j['job_id']}.exr").is_file()
    expected = [f"irradiance_L{k}" for k in range(3)] + [f"ao_L{k}" for k in range(3)] + ["height_L0"]
    for name in expected:
        assert (out / "slices" / f"{name}.exr").is_file()
        assert (out / "previews" / f"{name}.png").is_file()
    m = json.loads((out / "manifest.json").read_text())
    assert m["zone"] == "harbour" and m["tod"] == "noon"
    assert m["products"] == ["irradiance", "ao", "height"]
    assert m["levels"] == [1.0, 3.0, 6.0] and m["samples"] == 4 and m["seed"] == 7
    assert m["baker_version"] == "fake-1"
    assert set(m["inputs"]) == {"zone.toml", "geometry/ground.glb", "lighting/noon.toml"}
    assert m["inputs"]["zone.toml"] == hashlib.sha256((zone_dir / "zone.toml").read_bytes()).hexdigest()
    assert {"geometry", "lighting", "all"} <= set(m["input_hash"])
    # 7 slices + 7 previews + 6 error previews (irradiance and ao levels), then the assembled
    # textures and their previews (bakefarm.texture)
    assert len(m["outputs"]) == 14 + 6 + 3 + 4
    for name in ("irradiance.exr", "ao.exr", "height.exr"):
        assert (out / name).is_file()
    for o in m["outputs"]:
        assert hashlib.sha256((out / o["path"]).read_bytes()).hexdigest() == o["sha256"]
    s = read_slice_exr(out / "slices" / "irradiance_L1.exr")
    assert s.attrs["bakefarm:height"] == 3.0 and s.attrs["bakefarm:samples"] == 4
    assert s.attrs["bakefarm:seed"] == "7" and s.attrs["bakefarm:baker_version"] == "fake-1"
    assert s.attrs["bakefarm:zone"] == "harbour" and s.attrs["bakefarm:tod"] == "noon"
    assert np.isfinite(s.values).all()
    assert "manifest" in capsys.readouterr().out


def test_bake_reproducible_and_tiling_independent_with_fake_worker(zone_dir, fake_worker, tmp_path):
    assert _bake(zone_dir, tmp_path / "a", fake_worker) == 0
    assert _bake(zone_dir, tmp_path / "b", fake_worker, "--samples", "4") == 0
    text = (zone_dir / "zone.toml").read_text().replace("tile_size = 16", "tile_size = 8")
    (zone_dir / "zone.toml").write_text(text)
    assert _bake(zone_dir, tmp_path / "c", fake_worker) == 0
    ma = json.loads((tmp_path / "a" / "manifest.json").read_text())
    mb = json.loads((tmp_path / "b" / "manifest.json").read_text())
    mc = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert ma == mb
    def level_outputs(m):  # the textures carry zone.toml's hash, which changed with tile_size
        return [o for o in m["outputs"] if o["path"].startswith(("slices/", "previews/"))
                and "_contact" not in o["path"] and "_section" not in o["path"]]

    assert level_outputs(ma) == level_outputs(mc)  # different tiling, same bytes
    assert (tmp_path / "a" / "manifest.json").read_bytes() == (tmp_path / "b" / "manifest.json").read_bytes()


def test_empty_level_filled_from_nearest_with_fake_worker(zone_dir, fake_worker, tmp_path, monkeypatch):
    monkeypatch.setenv("FAKE_EMPTY_LEVEL", "1")
    out = tmp_path / "out"
    assert _bake(zone_dir, out, fake_worker, "--products", "ao") == 0
    l0 = read_slice_exr(out / "slices" / "ao_L0.exr")
    l1 = read_slice_exr(out / "slices" / "ao_L1.exr")
    assert l1.attrs["bakefarm:filled_from_level"] == 0  # tie between L0 and L2: the lower wins
    # L1 = box-downsampled L0 (computed before rounding to half, so compare loosely)
    np.testing.assert_allclose(l1.values, resample(l0.values, 16), rtol=2e-3)
    assert (l1.valid == 0).all()
    m = json.loads((out / "manifest.json").read_text())
    (f1,) = [f for f in m["fill"] if f["level"] == 1]
    assert f1["from_level"] == 0 and not f1["had_values"]
    assert m["tod"] is None and "lighting" not in m["input_hash"]


def test_geometry_products_need_no_tod_with_fake_worker(zone_dir, fake_worker, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["bake", str(zone_dir), "--out", str(out), "--products", "height", "--worker", str(fake_worker)])
    assert rc == 0, capsys.readouterr().err
    assert sorted(p.name for p in (out / "slices").iterdir()) == ["height_L0.exr"]


def test_irradiance_needs_tod(zone_dir, tmp_path, capsys):
    rc = main(["bake", str(zone_dir), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("bakefarm: error: ") and "--tod" in err


@pytest.mark.parametrize("code,want_rc", [("1", 1), ("2", 2)])
def test_worker_failure_reports_stderr_with_fake_worker(zone_dir, fake_worker, tmp_path, capsys, monkeypatch, code,
                                                        want_rc):
    monkeypatch.setenv("FAKE_WORKER_FAIL", code)
    rc = _bake(zone_dir, tmp_path / "out", fake_worker)
    err = capsys.readouterr().err
    assert rc == want_rc
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("bakefarm: error: bakefarm-worker")
    assert f"exit code {code}" in err and "boom at texel 3" in err
    assert "Traceback" not in err


def test_missing_worker(zone_dir, tmp_path, capsys, monkeypatch):
    rc = _bake(zone_dir, tmp_path / "out", tmp_path / "no-such-worker")
    err = capsys.readouterr().err
    assert rc == 1 and "no-such-worker: not an executable file" in err
    monkeypatch.setenv("BAKEFARM_WORKER", str(tmp_path / "nothing"))
    with pytest.raises(BakeError, match="BAKEFARM_WORKER"):
        find_worker()


def test_find_worker_order_with_fake_worker(fake_worker, monkeypatch, tmp_path):
    (tmp_path / "x").mkdir()
    other = zonekit.make_fake_worker(tmp_path / "x")
    monkeypatch.setenv("BAKEFARM_WORKER", str(other))
    assert find_worker(fake_worker) == fake_worker.absolute()
    assert find_worker() == other.absolute()
    monkeypatch.delenv("BAKEFARM_WORKER")
    built = repo_root() / "build" / "baker-worker" / "bakefarm-worker"
    bindir = tmp_path / "bin"
    bindir.mkdir()
    shutil.copy(fake_worker, bindir / "bakefarm-worker")
    monkeypatch.setenv("PATH", str(bindir))
    assert find_worker() == (built if built.is_file() else bindir / "bakefarm-worker")
    if not built.is_file():
        monkeypatch.setenv("PATH", str(tmp_path / "empty"))
        with pytest.raises(BakeError, match="not found"):
            find_worker()


def test_usage_errors_single_line(capsys, zone_dir):
    for argv in (["frobnicate"], ["bake"], ["bake", str(zone_dir), "--out", "x", "--products", "light"],
                 ["bake", str(zone_dir), "--out", "x", "--samples", "0"], ["examples"],
                 ["bake", str(zone_dir), "--out", "x", "--quality", "ultra"]):
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2, argv
        assert len(err.strip().splitlines()) == 1 and err.startswith("bakefarm: error: "), (argv, err)
    assert main([]) == 2  # bare `bakefarm`: the list of commands (tests/test_cli_errors.py)
    assert main(["--help"]) == 0


def test_cli_subprocess_no_traceback(tmp_path):
    """The installed entry point: exit code 2, one line, no traceback."""
    z = zonekit.make_zone(tmp_path)
    (z / "zone.toml").write_text((z / "zone.toml").read_text().replace("resolution = 32", "resolution = 500"))
    r = subprocess.run([sys.executable, "-c", "import sys; from bakefarm.cli import main; sys.exit(main())",
                        "validate", str(z)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip() == ("bakefarm: error: zones/harbour/zone.toml: field 'resolution': "
                                "500 is not a power of two")


def test_examples_command_calls_create_examples(monkeypatch, tmp_path, capsys):
    import types

    calls = []
    mod = types.ModuleType("bakefarm_tools.examples")
    mod.create_examples = lambda d, delft_source=None: calls.append((d, delft_source)) or [d / "zones" / "x"]
    monkeypatch.setitem(sys.modules, "bakefarm_tools.examples", mod)
    assert main(["examples", "create", str(tmp_path / "ex")]) == 0
    assert calls == [(tmp_path / "ex", None)]


REAL = repo_root() / "build" / "baker-worker" / "bakefarm-worker"


def test_real_worker_smoke(zone_dir, tmp_path, capsys):
    if not (REAL.is_file() and os.access(REAL, os.X_OK)):
        pytest.fail(f"the C++ worker is not built: {REAL} (run make build)")
    out = tmp_path / "out"
    rc = main(["bake", str(zone_dir), "--tod", "noon", "--out", str(out), "--worker", str(REAL),
               "--threads", "2", "--samples", "2"])
    assert rc == 0, capsys.readouterr().err
    s = read_slice_exr(out / "slices" / "irradiance_L0.exr")
    assert np.isfinite(s.values).all() and (s.values >= 0).all()
