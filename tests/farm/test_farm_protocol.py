"""The worker protocol against a real server, with simulated workers (Python clients), on
SQLite and PostgreSQL."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import httpx
import yaml
from farmkit import REPO, WORKER_TOKEN, submit_zone, submitter, wait_bake

from bakefarm_tools.farm_sim import SimulatedWorker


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
    # read at once: a worker idle for lease_seconds is "lost", and the assembly below may take
    # that long on a loaded machine
    m = httpx.get(farm.url + "/metrics").text
    assert "bakefarm_leases_total 14.0" in m
    assert 'bakefarm_jobs{state="done"} 14.0' in m
    assert "bakefarm_workers 2.0" in m
    assert "bakefarm_job_seconds_count 14.0" in m
    for bk in bakes:
        d = wait_bake(farm.url, bk["bake_id"])
        assert d["state"] == "done", d["message"]
        assert d["progress"]["fraction"] == 1.0
        out = Path(d["result_dir"])
        levels = 1 if bk["product"] == "height" else 2
        assert sorted(p.name for p in (out / "slices").iterdir()) == [f"{bk['product']}_L{k}.exr"
                                                                      for k in range(levels)]
        paths = {o["path"] for o in d["outputs"]}
        assert "manifest.json" in paths and f"slices/{bk['product']}_L0.exr" in paths
        with submitter(farm.url) as c:  # outputs are blobs too
            o = next(o for o in d["outputs"] if o["path"] == "manifest.json")
            assert hashlib.sha256(c.get(f"/blobs/{o['sha256']}").content).hexdigest() == o["sha256"]


def test_lease_job_document_names_inputs_by_hash(farm, zone):
    submit_zone(farm.url, zone, "noon", ("irradiance",))
    with sim(farm) as w:
        lease = w.lease(0)
        job = lease.job
        g = job["zone"]["geometry"]
        city_sha = hashlib.sha256((zone / "geometry/city.glb").read_bytes()).hexdigest()
        assert g == [{"name": "city.glb", "sha256": city_sha}]
        r = w.get_blob(g[0]["sha256"])
        assert r.status_code == 200 and r.content == (zone / "geometry/city.glb").read_bytes()
        assert job["schema"] == "bakefarm.job/1" and job["product"] == "irradiance"
        assert lease.lease_expiry.endswith("Z")


def test_a_stored_job_the_schema_refuses_fails_its_bake_naming_the_field(farm):
    """Never sent, never a 500 loop: the lease fails the job at once and leases on."""
    doc = json.loads((REPO / "baker-worker/tests/fixtures/jobs/ao-required.json").read_text())
    doc["settings"]["estimator"] = "magic"
    bake_id = farm.state.farm.create_bake(zone="plaza", tod=None, product="ao", quality="preview", source="artist",
                                          jobs=[doc], key="e" * 64, assemble=False)
    with sim(farm) as w:
        assert w.lease(0) is None  # 204: the only job was refused
    d = wait_bake(farm.url, bake_id)
    assert d["state"] == "failed"
    assert "does not match the protocol's schema" in d["message"] and "settings.estimator" in d["message"], d


def test_a_batch_lease_and_heartbeat_over_http(farm, zone):
    """max_jobs takes several jobs of one bake, each its own lease; one heartbeat renews them and
    answers each on its own (a lost lease's 409 does not fail the others); each result is its own
    upload; a lease without max_jobs is the single-job document as before."""
    submit_zone(farm.url, zone, "noon", ("irradiance",))  # 5 jobs
    with sim(farm, "a") as a:
        single = a.lease_raw(0).json()
        assert set(single) == {"lease_id", "lease_expiry", "job"}  # no `more`: the old document
        batch = a.lease_batch(3)  # the only worker online: all 3 of the 4 left
        assert len(batch) == 3 and len({x.lease_id for x in batch} | {single["lease_id"]}) == 4
        assert len({x.job["job_id"] for x in batch} | {single["job"]["job_id"]}) == 4
        assert a.complete(batch[0]).status_code == 201
        b = sim(farm, "b")
        r = a.heartbeat_batch([batch[0], batch[1], single["lease_id"]], 1, 2)
        assert r.status_code == 200, r.text
        got = r.json()["leases"]
        assert [(x["lease_id"], x["status"], x["action"]) for x in got] == [
            (batch[0].lease_id, 409, None), (batch[1].lease_id, 200, "continue"), (single["lease_id"], 200, "continue")]
        assert "no longer held" in got[0]["detail"] and got[1]["lease_expiry"].endswith("Z")
        assert [x["status"] for x in b.heartbeat_batch([batch[1]]).json()["leases"]] == [403]  # not b's
        assert a.http.post("/leases/heartbeat", json={"leases": []}, headers=a.auth).status_code == 422
        assert a.lease_raw(0).status_code == 200  # the fifth job, single
        assert b.http.post(f"/workers/{b.worker_id}/lease", params={"max_jobs": 33},
                           headers=b.auth).status_code == 422
        for x in batch[1:]:
            assert a.complete(x).status_code == 201
        assert b.lease_batch(4) == []  # 204
        b.close()


def test_openapi_yaml_matches_the_running_app(farm):
    served = httpx.get(farm.url + "/openapi.json").json()
    committed = yaml.safe_load((REPO / "services" / "openapi.yaml").read_text())
    assert committed == served, "services/openapi.yaml is stale: run .venv/bin/python -m bakefarm_service.openapi"


OPERATION_IDS = {
    ("post", "/api/v1/workers/register"): "registerWorker", ("get", "/api/v1/workers"): "listWorkers",
    ("post", "/api/v1/workers/{worker_id}/lease"): "leaseJob",
    ("post", "/api/v1/leases/{lease_id}/heartbeat"): "heartbeat",
    ("post", "/api/v1/leases/heartbeat"): "heartbeatLeases",
    ("put", "/api/v1/leases/{lease_id}/result"): "uploadResult",
    ("post", "/api/v1/leases/{lease_id}/failure"): "reportFailure",
    ("post", "/api/v1/workers/{worker_id}/sign-off"): "signOff", ("post", "/api/v1/bakes"): "createBake",
    ("get", "/api/v1/bakes"): "listBakes", ("get", "/api/v1/bakes/{bake_id}"): "getBake",
    ("post", "/api/v1/bakes/{bake_id}/cancel"): "cancelBake", ("get", "/api/v1/blobs/{sha256}"): "getBlob",
    ("put", "/api/v1/blobs/{sha256}"): "putBlob", ("post", "/api/v1/blobs/missing"): "missingBlobs",
    ("get", "/api/v1/health"): "health", ("get", "/metrics"): "metrics", ("post", "/api/v1/vcs/webhook"): "vcsWebhook",
    ("get", "/api/v1/vcs/status"): "vcsStatus", ("get", "/api/v1/events"): "streamEvents",
    ("get", "/api/v1/bakes/{bake_id}/texture"): "getBakeTexture", ("get", "/api/v1/vcs/commits/{sha}"): "vcsCommit",
    ("get", "/api/v1/bakes/{bake_id}/geometry"): "getBakeGeometry",
    ("get", "/api/v1/bakes/{bake_id}/levels/{level}/preview"): "getLevelPreview",
    ("get", "/api/v1/farm/history"): "farmHistory",
}


def _spec() -> dict:
    return yaml.safe_load((REPO / "services" / "openapi.yaml").read_text())


def test_every_operation_has_its_hand_chosen_camel_case_id():
    import re

    ops = {(m, p): op.get("operationId") for p, item in _spec()["paths"].items() for m, op in item.items()}
    assert ops == OPERATION_IDS
    for (m, p), op_id in ops.items():
        assert re.fullmatch(r"[a-z][a-z0-9]*(?:[A-Z][a-z0-9]+)*", op_id), f"{m} {p}: {op_id} is not camelCase"


def test_every_error_response_is_a_problem_and_the_job_document_is_closed():
    spec = _spec()
    for p, item in spec["paths"].items():
        for m, op in item.items():
            errors = {code: r for code, r in op["responses"].items() if int(code) >= 400}
            # only the two calls without parameters or credentials cannot be refused
            assert errors or op["operationId"] in ("listWorkers", "metrics"), f"{m} {p} documents no error response"
            for code, r in errors.items():
                problem = {"schema": {"$ref": "#/components/schemas/Problem"}}
                assert r["content"] == {"application/problem+json": problem}, (m, p, code)
    schemas = spec["components"]["schemas"]
    # RFC 9457: type may be left out (it means about:blank)
    assert {"title", "status", "detail"} <= set(schemas["Problem"]["required"])
    assert "type" in schemas["Problem"]["properties"]
    assert schemas["Problem"]["properties"]["detail"]["type"] == "string"
    assert "HTTPValidationError" not in schemas

    def closed(schema, where, seen=()):
        if "$ref" in schema:
            name = schema["$ref"].rsplit("/", 1)[1]
            if name not in seen:
                closed(schemas[name], name, seen + (name,))
            return
        if schema.get("type") == "object" or "properties" in schema:
            assert schema.get("additionalProperties") is False, f"{where} is open"
        for key in ("oneOf", "anyOf", "allOf"):
            for sub in schema.get(key, []):
                closed(sub, where, seen)
        for k, sub in schema.get("properties", {}).items():
            closed(sub, f"{where}.{k}", seen)
        if "items" in schema:
            closed(schema["items"], f"{where}[]", seen)

    closed(schemas["LeasePublic"]["properties"]["job"], "job")


# The farm on an S3 store: tests/farm/test_s3_store.py (a real S3-compatible server, SeaweedFS).


def test_logs_are_json_lines_with_ids():
    import logging

    from bakefarm_service.logs import JsonFormatter

    rec = logging.LogRecord("bakefarm.farm", logging.INFO, __file__, 1, "leased", None, None)
    rec.__dict__.update(event="leased", job_id="z-noon-irradiance-L0-T0_0", worker_id="w" * 32, lease_id="l" * 32,
                        bake_id="b" * 32)
    d = json.loads(JsonFormatter().format(rec))
    assert d["msg"] == "leased" and d["level"] == "info" and d["ts"].endswith("Z")
    assert (d["job_id"], d["worker_id"], d["lease_id"], d["bake_id"]) == (rec.job_id, rec.worker_id, rec.lease_id,
                                                                          rec.bake_id)
