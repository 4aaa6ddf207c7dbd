"""The job document's fixtures (baker-worker/tests/fixtures/jobs, generated from the spec by
tests/farm/job_fixtures.py) are up to date, are what the server's model accepts, and the real
C++ worker leases, reads and bakes every one of them (SQLite and PostgreSQL)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
from pathlib import Path

import httpx
import numpy as np
import pygltflib
import pytest
import yaml
from farmkit import REPO, SUBMIT_TOKEN, WORKER_TOKEN, _glb, wait_until
from job_fixtures import OUT, SPEC, generate


def _fixtures(valid: bool = True) -> dict[str, dict]:
    return {p.name: json.loads(p.read_text()) for p in sorted(OUT.glob("*.json"))
            if p.name != "expected.json" and p.name.startswith("invalid_") != valid}


def test_fixtures_are_generated_from_the_checked_in_spec():
    want = generate(yaml.safe_load(SPEC.read_text(encoding="utf-8")))
    have = {p.name: p.read_text(encoding="utf-8") for p in OUT.glob("*.json")}
    assert sorted(have) == sorted(want), "run: .venv/bin/python tests/farm/job_fixtures.py"
    for name, text in want.items():
        assert have[name] == text, f"{name} is stale: run .venv/bin/python tests/farm/job_fixtures.py"


def test_fixtures_cover_each_product_each_sky_and_each_enum_value():
    names = set(_fixtures())
    products = ("irradiance", "ao", "height")
    assert {f"{p}-{kind}.json" for p in products for kind in ("required", "all-optional")} <= names
    assert {"sky-constant.json", "sky-gradient.json", "sky-envmap.json", "estimator-path.json", "estimator-cache.json",
            "sampler-sobol.json", "sampler-random.json"} <= names
    required = _fixtures()["ao-required.json"]
    assert "lighting" not in required and set(required["settings"]) == {"max_bounces", "include_direct", "ao_radius"}
    everything = _fixtures()["irradiance-all-optional.json"]
    assert "sun" in everything["lighting"] and "resources" in everything["zone"]["geometry"][0]
    assert set(everything["settings"]) >= {"estimator", "sampler", "target_rel_error", "cache_samples"}


def test_the_server_model_accepts_every_fixture_and_writes_it_back_unchanged():
    from bakefarm_service.schemas import JOB_DOCUMENT

    for name, doc in _fixtures().items():
        parsed = JOB_DOCUMENT.validate_python(doc)
        assert JOB_DOCUMENT.dump_python(parsed, mode="json", by_alias=True, exclude_unset=True) == doc, name


def test_the_server_model_refuses_every_invalid_fixture():
    from pydantic import ValidationError

    from bakefarm_service.schemas import JOB_DOCUMENT

    refused = _fixtures(valid=False)
    assert len(refused) > 50
    for doc in refused.values():
        with pytest.raises(ValidationError):
            JOB_DOCUMENT.validate_python(doc)


# --------------------------------------------------------------------------- the real worker


def _inputs(tmp: Path) -> dict[str, Path]:
    """Real files for the names the fixtures use: a ground quad (as .glb, and as .gltf + .bin) and a sky map."""
    ground = [(-8, 0, -8), (8, 0, -8), (8, 0, 8), (-8, 0, 8), (-2, 0.5, -2), (2, 0.5, -2), (0, 2, 2)]
    tris = [0, 2, 1, 0, 3, 2, 4, 6, 5]
    _glb(tmp / "city.glb", ground, tris)
    g = pygltflib.GLTF2().load(str(tmp / "city.glb"))
    (tmp / "city.bin").write_bytes(g.binary_blob())
    g.buffers[0].uri = "city.bin"
    g.set_binary_blob(b"")
    g.save_json(str(tmp / "city.gltf"))
    import OpenImageIO as oiio

    sky = tmp / "sky.exr"
    spec = oiio.ImageSpec(8, 4, 3, "float")
    out = oiio.ImageOutput.create(str(sky))
    out.open(str(sky), spec)
    out.write_image(np.full((4, 8, 3), 0.5, np.float32))
    out.close()
    return {"city.glb": tmp / "city.glb", "city.gltf": tmp / "city.gltf", "city.bin": tmp / "city.bin",
            "sky.exr": sky}


def _with_real_inputs(doc: dict, sha: dict[str, str]) -> dict:
    """The fixture with its hashes those of the real files of the same names (the example
    hashes of the spec name no real file); nothing else changes."""
    doc = json.loads(json.dumps(doc))
    for g in doc["zone"]["geometry"]:
        if "resources" not in g:
            g["name"] = "city.glb"  # one file, no buffers: the self-contained form
        g["sha256"] = sha[g["name"]]
        for r in g.get("resources", []):
            r["sha256"] = sha[r["name"]]
    sky = (doc.get("lighting") or {}).get("sky", {})
    if sky.get("type") == "envmap":
        sky["sha256"] = sha[sky["name"]]
    return doc


def test_the_real_worker_leases_reads_and_bakes_every_fixture(start_farm, tmp_path):
    worker_exe = Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))
    farm = start_farm()
    files = _inputs(tmp_path / "inputs")
    sha = {}
    with httpx.Client(base_url=farm.url + "/api/v1", headers={"Authorization": f"Bearer {SUBMIT_TOKEN}"},
                      timeout=60) as c:
        for name, path in files.items():
            data = path.read_bytes()
            sha[name] = hashlib.sha256(data).hexdigest()
            assert c.put(f"/blobs/{sha[name]}", content=data).status_code in (200, 201)
    fixtures = _fixtures()
    bakes = {}
    for i, (name, doc) in enumerate(fixtures.items()):
        job = _with_real_inputs(doc, sha)
        bakes[name] = farm.state.farm.create_bake(
            zone=job["zone"]["name"], tod="noon" if job["product"] == "irradiance" else None, product=job["product"],
            quality="preview", source="artist", jobs=[job], key=f"{i:064x}", assemble=False)
    log = open(tmp_path / "worker.log", "wb")
    proc = subprocess.Popen([str(worker_exe), "run", "--server", farm.url, "--token", WORKER_TOKEN,
                             "--name", "fixtures", "--cache", str(tmp_path / "cache"), "--threads", "1", "--wait", "2"],
                            stdout=log, stderr=subprocess.STDOUT)
    try:
        def finished():
            out = {}
            for name, bake_id in bakes.items():
                d = httpx.get(f"{farm.url}/api/v1/bakes/{bake_id}", timeout=60).json()
                out[name] = (d["jobs_detail"][0]["state"], d["jobs_detail"][0]["message"])
            return out if all(state in ("done", "failed") for state, _ in out.values()) else None

        final = wait_until(finished, 600, "every fixture job done or failed")
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    failed = {k: v for k, v in final.items() if v[0] != "done"}
    log_tail = (tmp_path / "worker.log").read_text()[-3000:]
    assert not failed, f"the worker refused fixtures the spec allows: {failed}\n{log_tail}"


def _local_form(doc: dict, files: dict[str, Path]) -> dict:
    """The job as ``bakefarm-worker bake --job`` reads it: inputs by path (docs/job-format.md)."""
    doc = json.loads(json.dumps(doc))
    doc["zone"]["geometry"] = [{"path": str(files["city.glb"])}]
    sky = (doc.get("lighting") or {}).get("sky", {})
    if sky.get("type") == "envmap":
        sky.pop("name", None)
        sky.pop("sha256", None)
        sky["path"] = str(files["sky.exr"])
    return doc


def test_the_real_worker_refuses_every_invalid_fixture_naming_the_field(tmp_path):
    """The other direction: what the spec refuses, the worker's reader refuses too (exit 2, one
    line naming the field), for one fixture of each kind of breakage (a worker process each is
    slow on a loaded machine; the worker's own JobFixtures ctest reads every one of them, the
    broken hashes included, in one process).  Here the document goes in by path."""
    worker_exe = Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))
    files = _inputs(tmp_path / "inputs")
    accepted = {}
    checked = 0
    kinds: dict[str, tuple[str, dict]] = {}
    for name, doc in _fixtures(valid=False).items():
        kinds.setdefault(name.split("-", 1)[1], (name, doc))  # the first of each kind
    for name, doc in kinds.values():
        if "sha256" in name:
            continue
        job = tmp_path / name
        job.write_text(json.dumps(_local_form(doc, files)))
        r = subprocess.run([str(worker_exe), "bake", "--job", str(job), "--out", str(tmp_path / "tile.exr"),
                            "--threads", "1"], capture_output=True, text=True, timeout=300)
        field = name.removeprefix("invalid_").split("-")[0].rsplit(".", 1)[-1]  # the key it breaks
        if r.returncode != 2 or field not in r.stderr:
            accepted[name] = (r.returncode, r.stderr.strip()[-300:])
        checked += 1
    assert checked >= 6
    assert not accepted, f"the worker took documents the spec refuses: {accepted}"
