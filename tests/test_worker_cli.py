"""The C++ worker's command line: results, progress lines, and one clear error per bad input."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import OpenImageIO as oiio
from testkit import box, ground, job_document, run_worker, write_glb


def read_channels(path):
    buf = oiio.ImageBuf(str(path))
    pixels = buf.get_pixels(oiio.FLOAT)
    return {name: pixels[..., i] for i, name in enumerate(buf.spec().channelnames)}, buf.spec()


def test_help_for_every_command(worker):
    for args in ([], ["bake"], ["bench"]):
        out = subprocess.run([str(worker), *args, "--help"], capture_output=True, text=True)
        assert out.returncode == 0
        assert "usage: bakefarm-worker" in out.stdout


def test_bake_writes_result_channels_and_progress(worker, tmp_path):
    geometry = write_glb(tmp_path / "city.glb", *ground(100))
    result = run_worker(worker, job_document([geometry]), tmp_path)
    assert result.returncode == 0, result.stderr
    events = [json.loads(line) for line in result.stdout.splitlines()]
    assert events[-1]["event"] == "done" and events[-1]["rays"] > 0
    assert any(e["event"] == "progress" and e["done"] == e["total"] == 16 for e in events)
    channels, spec = read_channels(tmp_path / "job.exr")
    assert set(channels) == {"R", "G", "B", "valid", "n", "var.R", "var.G", "var.B", "se.R", "se.G", "se.B"}
    assert spec.getattribute("bakefarm:product") == "irradiance"
    assert spec.getattribute("bakefarm:tile") == "0,0,16,16"
    assert (channels["valid"] == 1).all() and (channels["n"] == 8).all()
    for values in channels.values():
        assert np.isfinite(values).all()


def test_nan_vertex_is_rejected_naming_file_and_field(worker, tmp_path):
    positions, indices = box((0, 0, 0), (1, 1, 1))
    positions[5] = (math.nan, 0.0, 1.0)
    geometry = write_glb(tmp_path / "broken.glb", positions, indices)
    result = run_worker(worker, job_document([geometry]), tmp_path)
    assert result.returncode == 2
    message = result.stderr.strip()
    assert len(message.splitlines()) == 1
    assert "broken.glb" in message and "POSITION" in message and "vertex 5" in message


def test_malformed_gltf_is_rejected_naming_the_file(worker, tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    result = run_worker(worker, job_document([bad]), tmp_path)
    assert result.returncode == 2
    assert "bad.glb" in result.stderr and "malformed glTF" in result.stderr


def test_missing_geometry_file(worker, tmp_path):
    result = run_worker(worker, job_document([tmp_path / "nowhere.glb"]), tmp_path)
    assert result.returncode == 2
    assert "nowhere.glb" in result.stderr and "not found" in result.stderr


def test_bad_job_fields_name_the_field(worker, tmp_path):
    geometry = write_glb(tmp_path / "g.glb", *ground(10))
    cases = {
        "zone.resolution": lambda j: j["zone"].update(resolution=12),
        "zone.levels": lambda j: j["zone"].update(levels=[1, 2, 3, 4, 5, 6]),
        "zone.bounds.x1": lambda j: j["zone"]["bounds"].update(x1=-20),
        "surprise": lambda j: j.update(surprise=1),
    }
    for field, edit in cases.items():
        job = job_document([geometry])
        edit(job)
        result = run_worker(worker, job, tmp_path)
        assert result.returncode == 2, field
        assert f"field '{field}'" in result.stderr, result.stderr


def test_two_runs_give_identical_bytes(worker, tmp_path):
    positions, indices = box((-3, 0, -3), (3, 6, 3))
    g, gi = ground(50)
    geometry = write_glb(tmp_path / "scene.glb", positions + g, indices + [i + 8 for i in gi])
    job = job_document([geometry], samples=16)
    assert run_worker(worker, job, tmp_path, "a").returncode == 0
    assert run_worker(worker, job, tmp_path, "b").returncode == 0
    assert (tmp_path / "a.exr").read_bytes() == (tmp_path / "b.exr").read_bytes()


def test_zone_without_geometry_sees_only_sky(worker, tmp_path):
    job = job_document([], samples=16)
    result = run_worker(worker, job, tmp_path)
    assert result.returncode == 0, result.stderr
    channels, _ = read_channels(tmp_path / "job.exr")
    # A = pi * L for a constant sky and nothing else; half-float rounding only.
    np.testing.assert_allclose(channels["R"], math.pi * 0.5, rtol=1e-3)
    np.testing.assert_allclose(channels["B"], math.pi * 0.9, rtol=1e-3)
