"""The committed fuzz corpus (fuzz/corpus, docs/fuzzing.md) replayed as regression tests.

Every seed and every input a fuzzer once crashed on (``crash-*``) goes through the harness's own
property check, so a parser bug the fuzzers found stays fixed without running a fuzzer; the glTF
inputs also go through the real worker, which must bake them or refuse them as bad input (exit 2,
"error: <file>: field ..."), never fail another way.
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FUZZ = REPO / "fuzz"
sys.path.insert(0, str(FUZZ))

PYTHON_HARNESSES = {
    "zone_toml": "fuzz_zone_toml",
    "lighting_toml": "fuzz_lighting_toml",
    "gltf_python": "fuzz_gltf_python",
    "webhook": "fuzz_webhook",
    "verify_exr": "fuzz_verify_exr",
}


def _inputs(name: str) -> list[Path]:
    files = sorted((FUZZ / "corpus" / name).iterdir())
    assert files, f"fuzz/corpus/{name} is empty"
    return files


@pytest.mark.parametrize("name", sorted(PYTHON_HARNESSES))
def test_python_harness_property_holds_on_its_corpus(name):
    check = importlib.import_module(PYTHON_HARNESSES[name]).check
    for path in _inputs(name):
        try:
            check(path.read_bytes())
        except Exception as e:  # report which input broke the property
            raise AssertionError(f"fuzz/corpus/{name}/{path.name}: {type(e).__name__}: {e}") from e


def test_worker_bakes_or_refuses_each_gltf_input_as_bad_input(worker, tmp_path):
    """Exit 0 (baked) or 2 (InputError naming the file); an exit 1 is an internal failure that
    the farm would retry on every worker instead of failing the job as bad input."""
    outcomes = {}
    for path in _inputs("gltf_cpp"):
        geometry = tmp_path / ("scene.glb" if path.read_bytes()[:4] == b"glTF" else "scene.gltf")
        geometry.write_bytes(path.read_bytes())
        job = {
            "schema": "bakefarm.job/1", "job_id": "fuzz-replay",
            "zone": {"name": "fuzz", "bounds": {"x0": -1.0, "z0": -1.0, "x1": 2.0, "z1": 2.0},
                     "resolution": 8, "levels": [0.5], "geometry": [{"path": str(geometry)}]},
            "lighting": {"sky": {"type": "constant", "radiance": [1.0, 1.0, 1.0]}},
            "product": "ao", "level": 0, "tile": {"x": 0, "y": 0, "width": 8, "height": 8},
            "samples": 2, "seed": 1,
        }
        (tmp_path / "job.json").write_text(json.dumps(job))
        proc = subprocess.run([str(worker), "bake", "--job", str(tmp_path / "job.json"),
                               "--out", str(tmp_path / "out.exr")], capture_output=True, text=True, timeout=120)
        assert proc.returncode in (0, 2), f"{path.name}: exit {proc.returncode}: {proc.stderr.strip()}"
        if proc.returncode == 2:
            assert f"error: {geometry}: field '" in proc.stderr, f"{path.name}: {proc.stderr.strip()}"
        outcomes[path.name] = proc.returncode
        geometry.unlink()
    # the valid seeds still bake; the crash reproducers are refused, not baked
    assert outcomes["quad-indices-u16.glb"] == 0 and outcomes["textured-png.glb"] == 0, outcomes
    assert all(code == 2 for name, code in outcomes.items() if name.startswith(("crash-", "near-"))), outcomes


def test_upload_whose_product_attribute_is_an_array_is_refused_not_a_500():
    """bakefarm:product read back as a uint8 array ("ao" as two bytes); ``got != product``
    compared elementwise and raised ValueError, a 500 from the upload route (the verify_exr
    harness, in its first fuzz-smoke run)."""
    from bakefarm.farm.verify import ResultInvalid, verify_result

    data = (FUZZ / "corpus" / "verify_exr" / "crash-product-attribute-is-an-array.exr").read_bytes()
    with pytest.raises(ResultInvalid, match="header bakefarm:product = array"):
        verify_result(data, product="ao", width=8, height=8, job_id="fuzz-ao")
