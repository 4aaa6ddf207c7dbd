"""The worker protocol against a real server, with simulated workers (Python clients), on
SQLite and PostgreSQL."""

from __future__ import annotations

import hashlib
from pathlib import Path

import httpx
import yaml

from bakefarm.farm_sim import SimulatedWorker
from farmkit import REPO, WORKER_TOKEN, submit_zone, submitter, wait_bake


def sim(farm, name="sim") -> SimulatedWorker:
    w = SimulatedWorker(farm.url, WORKER_TOKEN, name)
    w.register()
    return w


def test_simulated_workers_bake_a_zone(farm, zone):
    bakes = submit_zone(farm.url, zone, "noon", ("irradiance", "ao", "height"))
    assert [b["product"] for b in bakes] == ["irradiance", "ao", "height"]
    assert [b["jobs"] for b in bakes] == [5, 5, 4]
    with sim(farm, "a") as a, sim(farm, "b") as b:
        n = 0
        while True:  # alternate the two workers
            done = 0
            for w in (a, b):
                lease = w.lease(0)
                if lease is not None:
                    assert w.heartbeat(lease, 1, 8).json()["action"] == "continue"
                    assert w.complete(lease).status_code == 201
                    done += 1
            n += done
            if not done:
                break
    assert n == 14
    for bk in bakes:
        d = wait_bake(farm.url, bk["bake_id"])
        assert d["state"] == "done", d["message"]
        assert d["progress"]["fraction"] == 1.0
        out = Path(d["result_dir"])
        levels = 1 if bk["product"] == "height" else 2
        assert sorted(p.name for p in (out / "slices").iterdir()) == [f"{bk['product']}_L{k}.exr" for k in range(levels)]
        paths = {o["path"] for o in d["outputs"]}
        assert "manifest.json" in paths and f"slices/{bk['product']}_L0.exr" in paths
        with submitter(farm.url) as c:  # outputs are blobs too
            o = next(o for o in d["outputs"] if o["path"] == "manifest.json")
            assert hashlib.sha256(c.get(f"/blobs/{o['sha256']}").content).hexdigest() == o["sha256"]
    m = httpx.get(farm.url + "/metrics").text
    assert "bakefarm_leases_total 14.0" in m
    assert 'bakefarm_jobs{state="done"} 14.0' in m
    assert "bakefarm_workers 2.0" in m
    assert "bakefarm_job_seconds_count 14.0" in m


def test_lease_job_document_names_inputs_by_hash(farm, zone):
    submit_zone(farm.url, zone, "noon", ("irradiance",))
    with sim(farm) as w:
        lease = w.lease(0)
        job = lease.job
        g = job["zone"]["geometry"]
        assert g == [{"name": "city.glb", "sha256": hashlib.sha256((zone / "geometry/city.glb").read_bytes()).hexdigest()}]
        r = w.get_blob(g[0]["sha256"])
        assert r.status_code == 200 and r.content == (zone / "geometry/city.glb").read_bytes()
        assert job["schema"] == "bakefarm.job/1" and job["product"] == "irradiance"
        assert lease.lease_expiry.endswith("Z")


def test_openapi_yaml_matches_the_running_app(farm):
    served = httpx.get(farm.url + "/openapi.json").json()
    committed = yaml.safe_load((REPO / "services" / "openapi.yaml").read_text())
    assert committed == served, "services/openapi.yaml is stale: run .venv/bin/python -m bakefarm_service.openapi"
