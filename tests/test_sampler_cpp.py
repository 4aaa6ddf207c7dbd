"""The engine sampler (engine/bakefarm_sampler.h, via build/baker-worker/bakefarm-sample) agrees
with the Python sampler (bakefarm.sampler); the HLSL and GLSL snippets compile."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bakefarm.sampler import ZoneTexture
from bakefarm.slices import LevelImage, write_slice_exr
from bakefarm.texture import assemble

REPO = Path(__file__).resolve().parents[1]
ENGINE = REPO / "engine"


@pytest.fixture(scope="module")
def sample_exe() -> Path:
    env = os.environ.get("BAKEFARM_SAMPLE")
    if env:
        path = Path(env)
    else:
        worker = Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))
        path = worker.parent / "bakefarm-sample"
    if not path.exists():
        pytest.fail(f"the C++ sampler checker is not built: {path} (run make build)")
    return path


@pytest.fixture(scope="module")
def texture(tmp_path_factory) -> Path:
    """A 128x128 irradiance texture with 6 levels of sharp-edged random values, over bounds
    that are far from the origin (float precision of positions matters there)."""
    tmp = tmp_path_factory.mktemp("cpp")
    res, heights = 128, [0.5, 2.0, 4.5, 9.0, 17.0, 40.0]
    bounds = [1200.0, -3400.0, 1584.0, -3080.0]
    rng = np.random.default_rng(11)
    common = {"bakefarm:zone": "synthetic", "bakefarm:levels": heights, "bakefarm:resolution": res,
              "bakefarm:bounds": bounds, "bakefarm:samples": 8, "bakefarm:seed": "3",
              "bakefarm:baker_version": "test", "bakefarm:tod": "noon", "bakefarm:min_valid_fraction": 0.05}
    for k in range(len(heights)):
        s = res >> k
        v = rng.gamma(2.0, 40.0, (s, s, 3)) * (1.0 + 5.0 * (rng.random((s, s, 1)) < 0.1))
        valid = rng.random((s, s))
        img = LevelImage("irradiance", k, s, v.astype(np.float16).astype(np.float32),
                         valid.astype(np.float16).astype(np.float32))
        write_slice_exr(tmp / "slices" / f"irradiance_L{k}.exr", img,
                        dict(common, **{"bakefarm:product": "irradiance", "bakefarm:level": k,
                                        "bakefarm:height": heights[k]}))
    manifest = {"zone": "synthetic", "tod": "noon", "levels": heights,
                "bounds": dict(zip(("x0", "z0", "x1", "z1"), bounds, strict=True)),
                "settings": {"include_direct": False}, "inputs": {}, "input_hash": {}}
    (tmp / "manifest.json").write_text(json.dumps(manifest))
    return assemble(tmp, tmp / "tex", previews=False).textures["irradiance"]


def test_cpp_and_python_agree_on_10000_random_points(sample_exe, texture, tmp_path):
    tex = ZoneTexture.open(texture)
    x0, z0, x1, z1 = tex.bounds
    rng = np.random.default_rng(2026)
    n = 10_000
    pts = np.c_[rng.uniform(x0 - 30, x1 + 30, n), rng.uniform(-5.0, 60.0, n), rng.uniform(z0 - 30, z1 + 30, n)]
    pts[:200, 1] = np.repeat(tex.heights, 200 // len(tex.heights) + 1)[:200]  # exactly on level heights
    pts = pts.astype(np.float32).astype(np.float64)  # the C++ side reads float32 positions
    f = tmp_path / "points.txt"
    np.savetxt(f, pts, fmt="%.9g")
    run = subprocess.run([str(sample_exe), str(texture), str(f)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    cpp = np.loadtxt(run.stdout.splitlines())
    assert cpp.shape == (n, 5)
    py, lod = tex.sample(pts)
    scale = float(np.abs(py).max())
    diff = np.abs(cpp[:, :4] - py)
    # float32 arithmetic on positions ~1.5 km from the origin: u carries ~1e-7 relative error,
    # ~1e-5 texel at 128 texels; values agree to a few 1e-6 of the value range.
    assert diff.max() <= 1e-5 * scale, (diff.max() / scale)
    assert np.median(diff) <= 1e-6 * scale
    assert np.abs(cpp[:, 4] - lod).max() <= 1e-5


def test_cpp_refuses_a_texture_without_metadata(sample_exe, texture, tmp_path):
    f = tmp_path / "p.txt"
    f.write_text("0 0 0\n")
    slice0 = texture.parent.parent / "slices" / "irradiance_L0.exr"
    run = subprocess.run([str(sample_exe), str(slice0), str(f)], capture_output=True, text=True)
    assert run.returncode == 2 and "not a bakefarm texture" in run.stderr


def test_shader_snippets_compile(tmp_path):
    if shutil.which("glslangValidator") is None:
        pytest.fail("glslangValidator is missing: apt-get install glslang-tools (make setup does)")
    shutil.copy(ENGINE / "bakefarm_sampler.glsl", tmp_path)
    shutil.copy(ENGINE / "bakefarm_sampler.hlsl", tmp_path)
    (tmp_path / "t.frag").write_text(
        "#version 450\n#extension GL_GOOGLE_include_directive : require\n"
        '#include "bakefarm_sampler.glsl"\n'
        "layout(location = 0) in vec3 worldPos;\nlayout(location = 0) out vec4 color;\n"
        "void main() { color = vec4(bakefarmAmbient(worldPos), 1.0); }\n")
    (tmp_path / "t.hlsl").write_text(
        '#include "bakefarm_sampler.hlsl"\n'
        "float4 main(float3 worldPos : TEXCOORD0) : SV_Target { return float4(BakefarmAmbient(worldPos), 1.0); }\n")
    g = subprocess.run(["glslangValidator", "-V", "t.frag", "-o", "t.spv"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert g.returncode == 0, g.stdout + g.stderr
    h = subprocess.run(["glslangValidator", "-D", "-V", "-S", "frag", "-e", "main", "t.hlsl", "-o", "h.spv"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert h.returncode == 0, h.stdout + h.stderr
