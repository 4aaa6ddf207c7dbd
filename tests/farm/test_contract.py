"""The contract test: a real farm bake (the app under uvicorn, real C++ workers, SQLite and
PostgreSQL) in which every request and every response that crosses the wire, errors included,
is validated against services/openapi.yaml by openapi-core (tests/farm/contractkit.py).

The C++ workers' own calls (register, long-poll lease, blob downloads, heartbeats, uploads,
sign-off) must all match the spec; the calls this test makes on purpose to be refused (no
token, a bad body, someone else's lease, a lease no longer held) must be answered with the
documented status and an RFC 9457 problem that matches the spec."""

from __future__ import annotations

import hashlib
import os
import subprocess
from pathlib import Path

import httpx
from contractkit import INVALID_ON_PURPOSE, WireRecorder, check
from farmkit import (
    REPO,
    SUBMIT_TOKEN,
    WORKER_TOKEN,
    ThreadServer,
    make_settings,
    stop_process,
    submit_zone,
    wait_bake,
    wait_until,
)

ON_PURPOSE = {INVALID_ON_PURPOSE: "1"}


def _worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


def _start_worker(url: str, name: str, tmp_path: Path) -> subprocess.Popen:
    log = open(tmp_path / f"{name}.log", "ab")
    return subprocess.Popen([str(_worker_exe()), "run", "--server", url, "--token", WORKER_TOKEN, "--name", name,
                             "--cache", str(tmp_path / f"cache-{name}"), "--threads", "1", "--wait", "2",
                             "--backoff-max", "2"], stdout=log, stderr=subprocess.STDOUT)


def _errors_on_purpose(url: str, zone: Path, done_bake: str) -> None:
    """Each refusal the protocol defines, provoked once (the server's answers are checked)."""
    api = url + "/api/v1"
    sub = {"Authorization": f"Bearer {SUBMIT_TOKEN}"}
    with httpx.Client(timeout=60) as c:
        assert c.get(f"{api}/blobs/{'0' * 64}", headers=ON_PURPOSE).status_code == 401  # no token
        assert c.get(f"{api}/blobs/{'0' * 64}", headers=sub).status_code == 404
        assert c.get(f"{api}/bakes/{'0' * 32}").status_code == 404
        assert c.get(f"{api}/bakes/not-an-id", headers=ON_PURPOSE).status_code == 422
        assert c.post(f"{api}/bakes", json={"zone": "plaza"}, headers={**sub, **ON_PURPOSE}).status_code == 422
        assert c.post(f"{api}/bakes/{done_bake}/cancel", headers=sub).status_code == 409
        assert c.post(f"{api}/workers/register", json={"name": "x", "hostname": "h", "version": "1", "threads": 1},
                      headers=sub).status_code == 403  # the submit token cannot register
        r = c.post(f"{api}/workers/register", json={"name": "contract", "hostname": "h", "version": "1",
                                                     "threads": 1}, headers={"Authorization": f"Bearer {WORKER_TOKEN}"})
        assert r.status_code == 201, r.text
        me = r.json()
        session = {"Authorization": f"Bearer {me['session_token']}"}
        assert c.post(f"{api}/workers/{'0' * 32}/lease", headers=session).status_code == 403  # another worker
        assert c.post(f"{api}/leases/{'0' * 32}/heartbeat", json={"done": 0, "total": 1},
                      headers=session).status_code == 404
        # a new bake of the same inputs (force): lease one of its jobs, give it up, then act on it
        bake = submit_zone(url, zone, None, ("height",), force=True)[0]
        lease = c.post(f"{api}/workers/{me['worker_id']}/lease", params={"wait": 30}, headers=session)
        assert lease.status_code == 200, lease.text
        lease_id = lease.json()["lease_id"]
        hb = c.post(f"{api}/leases/{lease_id}/heartbeat", json={"done": 1, "total": 8}, headers=session)
        assert hb.status_code == 200 and hb.json()["action"] == "continue", hb.text
        assert c.post(f"{api}/leases/{lease_id}/heartbeat", json={"done": -1, "total": 8},
                      headers={**session, **ON_PURPOSE}).status_code == 422
        bad = b"not an exr"
        r = c.put(f"{api}/leases/{lease_id}/result", content=bad, headers={
            **session, "Content-Type": "application/octet-stream", "X-Content-SHA256": hashlib.sha256(bad).hexdigest()})
        assert r.status_code == 422 and r.json()["check"] == "format", r.text  # refused: the job is queued again
        assert c.post(f"{api}/leases/{lease_id}/failure", json={"message": "x"}, headers=session).status_code == 409
        assert c.post(f"{api}/leases/{lease_id}/heartbeat", json={"done": 1, "total": 8},
                      headers=session).status_code == 409
        assert c.post(f"{api}/workers/{me['worker_id']}/sign-off", headers=session).status_code == 204
        # the one worker that may take the job refused it and signed off: the bake fails, saying why
        assert wait_bake(url, bake["bake_id"])["state"] == "failed"
        assert c.get(f"{api}/vcs/status").status_code == 404  # no repository is watched
        assert c.get(f"{api}/health").status_code == 200
        assert c.get(f"{api}/bakes", params={"limit": 0}, headers=ON_PURPOSE).status_code == 422
        assert c.get(f"{api}/workers").status_code == 200
        assert c.get(url + "/metrics").status_code == 200


def test_a_real_farm_bake_matches_the_spec_on_the_wire(tmp_path, db_url, zone):
    recorders: list[WireRecorder] = []

    def wrap(app):
        recorders.append(WireRecorder(app))
        return recorders[-1]

    server = ThreadServer(make_settings(tmp_path, db_url, heartbeat_interval_s=1.0), wrap=wrap)
    workers: list[subprocess.Popen] = []
    try:
        bakes = submit_zone(server.url, zone, "noon", ("irradiance", "ao", "height"))
        workers = [_start_worker(server.url, name, tmp_path) for name in ("w1", "w2")]
        for b in bakes:
            d = wait_bake(server.url, b["bake_id"], timeout=300)
            assert d["state"] == "done", d["message"]
        again = submit_zone(server.url, zone, "noon", ("irradiance",))  # the same inputs: that bake (200)
        assert again[0]["deduplicated"] and again[0]["bake_id"] == bakes[0]["bake_id"]
        for w in workers:
            stop_process(w, 60)
        wait_until(lambda: all(w["signed_off"] for w in httpx.get(server.url + "/api/v1/workers").json()
                               if w["name"] in ("w1", "w2")), 60, "the workers' sign-off")
        _errors_on_purpose(server.url, zone, bakes[0]["bake_id"])
    finally:
        for w in workers:
            stop_process(w, 60)
        server.stop()
    verdict = check(recorders[0].snapshot())
    assert verdict.violations == [], "\n".join(verdict.violations)
    seen = verdict.seen
    for op, status in [("missingBlobs", 200), ("putBlob", 201), ("createBake", 201), ("createBake", 200),
                       ("registerWorker", 201), ("leaseJob", 200), ("heartbeat", 200), ("getBlob", 200),
                       ("uploadResult", 201), ("signOff", 204), ("getBake", 200), ("listWorkers", 200),
                       ("health", 200), ("metrics", 200), ("reportFailure", 409),
                       # the refusals
                       ("getBlob", 401), ("getBlob", 404), ("getBake", 404), ("getBake", 422), ("createBake", 422),
                       ("cancelBake", 409), ("registerWorker", 403), ("leaseJob", 403), ("heartbeat", 404),
                       ("heartbeat", 422), ("uploadResult", 422), ("heartbeat", 409),
                       ("vcsStatus", 404), ("listBakes", 422)]:
        assert (op, status) in seen, f"{op} {status} never crossed the wire: {sorted(seen)}"
    # the C++ workers' own calls were among those checked
    for op, status in [("registerWorker", 201), ("leaseJob", 200), ("getBlob", 200), ("uploadResult", 201),
                       ("signOff", 204)]:
        assert (op, status) in verdict.seen_from_worker, f"no {op} {status} from a C++ worker"


def test_the_check_finds_what_breaks_the_spec():
    """The check has teeth: the error body the server sent before issue 10 (``{"detail", "field"}``),
    an answer outside the enum, an undocumented status and a request without its credentials
    are each a violation; the same exchanges made right are not."""
    from contractkit import Exchange

    lease = "/api/v1/leases/" + "0" * 32 + "/heartbeat"
    auth = {"authorization": "Bearer x", "content-type": "application/json"}
    hb = b'{"done": 1, "total": 2}'
    problem = b'{"type": "about:blank", "title": "Conflict", "status": 409, "detail": "no longer held", "field": null}'
    wrong = [
        Exchange("post", lease, "", auth, hb, 409, {"content-type": "application/json"},
                 b'{"detail": "no longer held", "field": null}'),
        Exchange("post", lease, "", auth, hb, 200, {"content-type": "application/json"},
                 b'{"action": "maybe", "lease_expiry": null}'),
        Exchange("post", lease, "", auth, hb, 418, {"content-type": "application/problem+json"}, problem),
        Exchange("post", lease, "", {"content-type": "application/json"}, hb, 200, {"content-type": "application/json"},
                 b'{"action": "continue", "lease_expiry": null}'),
    ]
    verdict = check(wrong)
    assert len(verdict.violations) == 4, verdict.violations
    right = [
        Exchange("post", lease, "", auth, hb, 409, {"content-type": "application/problem+json"}, problem),
        Exchange("post", lease, "", auth, hb, 200, {"content-type": "application/json"},
                 b'{"action": "continue", "lease_expiry": "2026-01-01T00:00:00Z"}'),
    ]
    assert check(right).violations == []
