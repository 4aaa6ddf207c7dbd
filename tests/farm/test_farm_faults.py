"""Faults and bad input against a real server, simulated workers, SQLite and PostgreSQL."""

from __future__ import annotations

import hashlib
import signal
import socket
import threading
import time
from datetime import datetime

import httpx
from farmkit import SUBMIT_TOKEN, WORKER_TOKEN, ServeProcess, submit_zone, submitter, wait_bake, wait_until
from sqlalchemy import update

from bakefarm.queue.models import Job
from bakefarm_tools.farm_sim import SimulatedWorker, result_exr


def sim(url, name="sim") -> SimulatedWorker:
    w = SimulatedWorker(url, WORKER_TOKEN, name)
    w.register()
    return w


def detail(url, bake_id):
    with submitter(url) as c:
        return c.get(f"/bakes/{bake_id}").json()


class FarmEvents:
    """The state machine's events of a ThreadServer (its ``on_event`` hook), to wait on."""

    def __init__(self, server):
        self.farm = server.state.farm
        self.seen: list[tuple[str, dict]] = []
        self.cond = threading.Condition()
        inner = self.farm.on_event

        def hook(kind, fields):
            inner(kind, fields)
            with self.cond:
                self.seen.append((kind, dict(fields)))
                self.cond.notify_all()

        self.farm.on_event = hook

    def wait(self, kind: str, timeout: float = 60.0, **match) -> dict:
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                for k, f in self.seen:
                    if k == kind and all(f.get(key) == v for key, v in match.items()):
                        return f
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no {kind} event {match} within {timeout} s: {self.seen[-10:]}")
                self.cond.wait(left)


def stop_past_lease(server, lease_id: str) -> None:
    """The worker holding ``lease_id`` stopped past its lease: its expiry is moved into the past
    (what ``lease_seconds`` of silence does, without waiting for it); the server's own
    expiry sweep then puts the job back."""
    with server.state.farm.engine.begin() as conn:
        conn.execute(update(Job.__table__).where(Job.__table__.c.lease_id == lease_id)
                     .values(lease_expiry=time.time() - 1.0))


def lease_expiry(lease) -> float:
    return datetime.fromisoformat(lease.lease_expiry.replace("Z", "+00:00")).timestamp()


def test_simulated_lease_expiry_requeues_and_late_uploads(start_farm, zone):
    farm = start_farm()
    events = FarmEvents(farm)
    (bake,) = submit_zone(farm.url, zone, None, ("height",))  # 4 jobs
    with sim(farm.url, "slow") as a, sim(farm.url, "fast") as b:
        la = a.lease(0)
        job = la.job
        # a stops past its lease: the sweep puts the job back in the queue
        stop_past_lease(farm, la.lease_id)
        events.wait("requeued", lease_id=la.lease_id, outcome="expired")
        assert a.heartbeat(la, 1, 2).status_code == 409
        # nobody leased it again: a's late upload is a valid result if it verifies
        r = a.upload(la, result_exr(job, width=3))
        assert r.status_code == 422 and r.json()["field"] == "body", r.text  # checked like any upload
        r = a.upload(la, result_exr(job))
        assert r.status_code == 201, r.text
        r = a.upload(la, result_exr(job))  # done once: the same result again is "identical"
        assert r.status_code == 200 and r.json()["sha256"] == hashlib.sha256(result_exr(job)).hexdigest()
        r = a.upload(la, result_exr(job, channels=("Y", "valid", "extra")))
        assert r.status_code == 409
        # a job leased again: the stopped worker's late upload is refused while b holds it
        la2 = a.lease(0)
        job2 = la2.job
        stop_past_lease(farm, la2.lease_id)
        events.wait("requeued", lease_id=la2.lease_id, outcome="expired")
        lb = b.lease(0)
        assert lb.job["job_id"] == job2["job_id"]
        assert a.upload(la2, result_exr(job2)).status_code == 409  # b holds it, nothing recorded
        assert b.complete(lb).status_code == 201
        assert a.upload(la2, result_exr(job2)).status_code == 200  # identical to the recorded one
        # the expiries hold nothing against a: it bakes the rest
        assert a.run_until_idle(wait=0) == 2
    d = wait_bake(farm.url, bake["bake_id"])
    assert d["state"] == "done", d["message"]
    outcomes = {j: [x["outcome"] for x in d["attempts"] if x["job_id"] == j] for j in (job["job_id"], job2["job_id"])}
    assert outcomes == {job["job_id"]: ["done"], job2["job_id"]: ["expired", "done"]}
    failures = {j["job_id"]: j["failures"] for j in d["jobs_detail"]}
    assert (failures[job["job_id"]], failures[job2["job_id"]]) == (0, 1)  # a recorded late result is no failure
    m = httpx.get(farm.url + "/metrics").text
    assert 'bakefarm_requeues_total{reason="expired"} 2.0' in m
    assert 'bakefarm_results_total{outcome="identical"} 2.0' in m


def test_simulated_single_worker_stopped_past_its_lease_still_finishes(start_farm, zone):
    """Row 2: the only worker stopped past its lease used to be excluded from the job for
    good: the bake hung in running with one job queued."""
    farm = start_farm()
    events = FarmEvents(farm)
    (bake,) = submit_zone(farm.url, zone, None, ("height",))
    with sim(farm.url, "solo") as w:
        lease = w.lease(0)
        stop_past_lease(farm, lease.lease_id)
        events.wait("requeued", lease_id=lease.lease_id, outcome="expired")
        assert w.heartbeat(lease, 1, 2).status_code == 409
        assert w.run_until_idle(wait=0) == 4
    d = wait_bake(farm.url, bake["bake_id"])
    assert d["state"] == "done", d["message"]
    assert [a["outcome"] for a in d["attempts"] if a["job_id"] == lease.job["job_id"]] == ["expired", "done"]


def test_simulated_job_failing_everywhere_fails_after_max_attempts(start_farm, zone):
    farm = start_farm(max_attempts=3)
    (bake,) = submit_zone(farm.url, zone, None, ("height",))
    workers = [sim(farm.url, f"w{i}") for i in range(4)]
    target = None
    for i, w in enumerate(workers[:3]):
        lease = w.lease(0)
        target = target or lease.job["job_id"]
        assert lease.job["job_id"] == target  # the same (first) job each time: the others are excluded
        r = w.fail(lease, f"segfault on w{i}")
        assert r.status_code == 200
        assert r.json()["state"] == ("failed" if i == 2 else "queued")
    d = wait_bake(farm.url, bake["bake_id"])
    assert d["state"] == "failed"
    for i in range(3):
        assert f"segfault on w{i}" in d["message"]
    assert "failed after 3 attempts" in d["message"]
    job = next(j for j in d["jobs_detail"] if j["job_id"] == target)
    assert job["state"] == "failed" and job["failures"] == 3
    assert {j["state"] for j in d["jobs_detail"] if j["job_id"] != target} == {"cancelled"}
    assert workers[3].lease(0) is None  # nothing left to do
    for w in workers:
        w.close()


def test_simulated_bad_input_fails_the_bake_at_once_with_the_workers_message(start_farm, zone):
    """Row 2: bad input used to be retried and blocklisted every worker within 0.05 s; the bake
    sat with its jobs queued and no message."""
    farm = start_farm()
    (bake,) = submit_zone(farm.url, zone, None, ("height",))
    why = "zones/plaza/geometry/city.glb: accessor 3 past its buffer"
    with sim(farm.url, "w0") as w0, sim(farm.url, "w1") as w1:
        held = w1.lease(0)
        lease = w0.lease(0)
        r = w0.fail(lease, why, bad_input=True)
        assert r.status_code == 200 and r.json()["state"] == "failed", r.text
        d = detail(farm.url, bake["bake_id"])
        assert d["state"] == "failed"
        assert f"{lease.job['job_id']} failed: bad input: {why}" in d["message"], d["message"]
        job = next(j for j in d["jobs_detail"] if j["job_id"] == lease.job["job_id"])
        assert (job["state"], job["failures"]) == ("failed", 1)
        assert [a["outcome"] for a in d["attempts"] if a["lease_id"] == lease.lease_id] == ["bad_input"]
        assert w1.heartbeat(held, 1, 2).json()["action"] == "abort"
        # nobody was blocklisted: both bake the next bake
        (again,) = submit_zone(farm.url, zone, None, ("height",), force=True)
        assert w0.lease(0).job["job_id"] and w1.lease(0).job["job_id"]
    m = httpx.get(farm.url + "/metrics").text
    assert "bakefarm_job_failures_total 1.0" in m


def test_simulated_a_job_no_online_worker_may_take_fails_naming_them(start_farm, zone):
    """Row 2: the one worker failed a job; nothing noticed that nobody else could take it."""
    farm = start_farm()
    (bake,) = submit_zone(farm.url, zone, None, ("height",))
    with sim(farm.url, "solo") as w:
        lease = w.lease(0)
        r = w.fail(lease, "out of memory")
        assert r.status_code == 200 and r.json()["state"] == "failed", r.text
    d = detail(farm.url, bake["bake_id"])
    assert d["state"] == "failed"
    assert f"{lease.job['job_id']} failed: no worker may take it" in d["message"], d["message"]
    assert f"worker solo ({w.worker_id[:8]}) failed: out of memory" in d["message"]


def test_simulated_with_no_worker_online_a_bake_waits_and_says_so(start_farm, zone):
    farm = start_farm(lease_seconds=2.0, heartbeat_interval_s=0.5)
    (bake,) = submit_zone(farm.url, zone, None, ("height",))
    wait_until(lambda: detail(farm.url, bake["bake_id"])["message"] == "waiting: no worker online", 60,
               "the bake to say that it waits")
    assert detail(farm.url, bake["bake_id"])["state"] == "queued"
    with sim(farm.url, "late") as w:
        wait_until(lambda: detail(farm.url, bake["bake_id"])["message"] == "", 60, "the message to clear")
        assert w.run_until_idle(wait=0) == 4
    assert wait_bake(farm.url, bake["bake_id"])["state"] == "done"


def test_simulated_worker_states_lost_after_a_lease(start_farm, zone):
    """Row 9: a killed worker stayed ``online`` for a lease + 60 s."""
    # a lease long enough that the first look comes within it on a loaded machine (1 s was not)
    farm = start_farm(lease_seconds=5.0, heartbeat_interval_s=0.2)
    url = farm.url + "/api/v1/workers"
    with sim(farm.url, "here") as w:
        assert [(x["state"], x["online"]) for x in httpx.get(url).json()] == [("online", True)]
        wait_until(lambda: httpx.get(url).json()[0]["state"] == "lost", 30, "the silent worker to be lost")
        assert httpx.get(url).json()[0]["online"] is False
        m = httpx.get(farm.url + "/metrics").text
        assert "bakefarm_workers 0.0" in m and 'bakefarm_workers_by_state{state="lost"} 1.0' in m
        assert w.lease(0) is None  # seen again
        assert httpx.get(url).json()[0]["state"] == "online"
        assert w.sign_off().status_code == 204
    assert httpx.get(url).json()[0]["state"] == "signed_off"


def test_simulated_bad_uploads_rejected_and_retried(start_farm, zone):
    farm = start_farm(max_attempts=6, blocklist_after=10)
    (bake,) = submit_zone(farm.url, zone, None, ("ao",))
    ws = [sim(farm.url, f"w{i}") for i in range(6)]
    cases = [
        (b"not an exr at all", "body", "OpenEXR"),
        (lambda j: result_exr(j, width=3), "body", "tile is"),
        (lambda j: result_exr(j, channels=("Y", "valid")), "body", "channels n, var.Y missing"),
        (lambda j: result_exr(dict(j, job_id="someone-else")), "body", "bakefarm:job_id"),
        ("bad-hash", "X-Content-SHA256", "hashes to"),
    ]
    target = None
    for i, (w, (body, field, why)) in enumerate(zip(ws, cases, strict=False)):
        lease = w.lease(0)
        target = target or lease.job["job_id"]
        assert lease.job["job_id"] == target  # each worker that failed it is kept off it
        if body == "bad-hash":
            r = w.upload(lease, result_exr(lease.job), sha256="0" * 64)
        else:
            r = w.upload(lease, body(lease.job) if callable(body) else body)
        assert r.status_code == 422, r.text
        assert r.json()["field"] == field and why in r.json()["detail"]
        assert w.heartbeat(lease).status_code == 409  # the lease is gone: the job is back in the queue
        j = next(x for x in detail(farm.url, bake["bake_id"])["jobs_detail"] if x["job_id"] == target)
        assert (j["state"], j["failures"]) == ("queued", i + 1)
    lease = ws[5].lease(0)
    assert lease.job["job_id"] == target
    assert ws[5].complete(lease).status_code == 201
    d = detail(farm.url, bake["bake_id"])
    j = next(x for x in d["jobs_detail"] if x["job_id"] == target)
    assert j["state"] == "done"
    assert [a["outcome"] for a in d["attempts"] if a["job_id"] == target] == ["rejected"] * 5 + ["done"]
    for w in ws:
        w.close()


def test_auth_401_403(farm, zone):
    url = farm.url + "/api/v1"
    with sim(farm.url, "a") as a, sim(farm.url, "b") as b:
        submit_zone(farm.url, zone, None, ("height",))
        la = a.lease(0)
        calls = [
            ("POST", "/workers/register", {"json": {"name": "x", "hostname": "h", "version": "1", "threads": 1}}),
            ("POST", f"/workers/{a.worker_id}/lease", {}),
            ("POST", f"/leases/{la.lease_id}/heartbeat", {"json": {"done": 0, "total": 1}}),
            ("PUT", f"/leases/{la.lease_id}/result", {"content": b"x", "headers": {"X-Content-SHA256": "0" * 64}}),
            ("POST", f"/leases/{la.lease_id}/failure", {"json": {"message": "m"}}),
            ("POST", f"/workers/{a.worker_id}/sign-off", {}),
            ("POST", "/bakes", {"json": {}}),
            ("POST", "/bakes/" + "0" * 32 + "/cancel", {}),
            ("PUT", "/blobs/" + "0" * 64, {"content": b"x"}),
            ("POST", "/blobs/missing", {"json": {"sha256": []}}),
            ("GET", "/blobs/" + "0" * 64, {}),
        ]
        for method, path, kw in calls:
            hdrs = dict(kw.pop("headers", {}))
            r = httpx.request(method, url + path, headers=hdrs, **kw)
            assert r.status_code == 401, (method, path, r.status_code)
            r = httpx.request(method, url + path, headers={**hdrs, "Authorization": "Bearer nonsense-token"}, **kw)
            assert r.status_code == 401, (method, path, r.status_code)
            kw["headers"] = hdrs
        wrong = {
            "register": [SUBMIT_TOKEN, a.session_token],
            "worker": [SUBMIT_TOKEN, WORKER_TOKEN, b.session_token],
            "submit": [WORKER_TOKEN, a.session_token],
        }
        kinds = ["register", "worker", "worker", "worker", "worker", "worker", "submit", "submit", "submit", "submit"]
        for (method, path, kw), kind in zip(calls, kinds, strict=False):
            for tok in wrong[kind]:
                hdrs = {**kw.get("headers", {}), "Authorization": f"Bearer {tok}"}
                r = httpx.request(method, url + path, headers=hdrs, **{k: v for k, v in kw.items() if k != "headers"})
                assert r.status_code == 403, (method, path, tok[:6], r.status_code, r.text)
        # the lease still belongs to a, untouched by all of that
        assert a.heartbeat(la, 1, 2).json()["action"] == "continue"
        # read-only views are open; blobs need any valid credential
        assert httpx.get(url + "/bakes").status_code == 200
        assert httpx.get(url + "/health").json()["status"] == "ok"


def test_malformed_bodies_422_name_the_field(farm, zone):
    url = farm.url + "/api/v1"
    reg = {"Authorization": f"Bearer {WORKER_TOKEN}"}
    r = httpx.post(url + "/workers/register", json={"name": "x", "hostname": "h", "version": "1"}, headers=reg)
    assert r.status_code == 422 and r.json()["field"] == "threads"
    r = httpx.post(url + "/workers/register", json={"name": "x", "hostname": "h", "version": "1", "threads": 0},
                   headers=reg)
    assert r.status_code == 422 and r.json()["field"] == "threads"
    r = httpx.post(url + "/workers/register", content=b"{not json", headers={**reg, "Content-Type": "application/json"})
    assert r.status_code == 422
    with sim(farm.url) as w:
        submit_zone(farm.url, zone, None, ("height",))
        lease = w.lease(0)
        r = w.http.post(f"/leases/{lease.lease_id}/heartbeat", json={"done": -1, "total": 4}, headers=w.auth)
        assert r.status_code == 422 and r.json()["field"] == "done"
        for body, field in (({"done": 2 ** 63, "total": 4}, "done"), ({"done": 0, "total": 2 ** 31}, "total")):
            r = w.http.post(f"/leases/{lease.lease_id}/heartbeat", json=body, headers=w.auth)
            assert r.status_code == 422 and r.json()["field"] == field, r.text  # was 500
        r = w.http.post(f"/leases/{lease.lease_id}/failure", json={"message": "m", "bad_input": "yes"},
                        headers=w.auth)
        assert r.status_code == 422 and r.json()["field"] == "bad_input", r.text
        r = w.http.post(f"/leases/{lease.lease_id}/failure", json={"bad_input": True}, headers=w.auth)
        assert r.status_code == 422 and r.json()["field"] == "message"
        r = w.http.post(f"/workers/{w.worker_id}/lease", params={"wait": 61}, headers=w.auth)
        assert r.status_code == 422 and r.json()["field"] == "query.wait"
        r = w.http.post("/leases/not-a-lease/heartbeat", json={"done": 0, "total": 0}, headers=w.auth)
        assert r.status_code == 422 and r.json()["field"] == "path.lease_id"
        r = w.http.put(f"/leases/{lease.lease_id}/result", content=b"x", headers={**w.auth, "X-Content-SHA256": "abc"})
        assert r.status_code == 422 and r.json()["field"] == "header.x-content-sha256"
    sub = {"Authorization": f"Bearer {SUBMIT_TOKEN}"}
    good = {"zone": "plaza", "product": "height", "files": [{"path": "zone.toml", "sha256": "0" * 64}]}
    for patch, field in (({"product": "light"}, "product"), ({"zone": "Bad Name"}, "zone"),
                         ({"files": [{"path": "../../etc/passwd", "sha256": "0" * 64}]}, "files.0.path"),
                         ({"files": [{"path": "/etc/passwd", "sha256": "0" * 64}]}, "files.0.path"),
                         ({"files": [{"path": "zone.toml", "sha256": "XYZ"}]}, "files.0.sha256"),
                         ({"priority": 0}, "priority"), ({"surprise": 1}, "surprise"),
                         ({"force": "yes"}, "force"), ({"force": 1}, "force")):
        r = httpx.post(url + "/bakes", json={**good, **patch}, headers=sub)
        assert r.status_code == 422, (patch, r.text)
        assert r.json()["field"] == field, (patch, r.json())
    # a blob that was never uploaded
    r = httpx.post(url + "/bakes", json=good, headers=sub)
    assert r.status_code == 422 and r.json()["field"] == "files[0].sha256"
    # an invalid zone: the server validates it itself and names the file and field
    bad = (zone / "zone.toml").read_text().replace("resolution = 16", "resolution = 17").encode()
    sha = hashlib.sha256(bad).hexdigest()
    assert httpx.put(url + f"/blobs/{sha}", content=bad, headers=sub).status_code == 201
    r = httpx.post(url + "/bakes", json={**good, "files": [{"path": "zone.toml", "sha256": sha}]}, headers=sub)
    assert r.status_code == 422 and r.json()["field"] == "files[plaza/zone.toml].resolution", r.json()
    # a blob whose bytes do not match its name
    r = httpx.put(url + "/blobs/" + "1" * 64, content=b"hello", headers=sub)
    assert r.status_code == 422 and r.json()["field"] == "body"


def test_blob_path_traversal_is_impossible(farm):
    url = farm.url + "/api/v1"
    with sim(farm.url) as w:
        for raw in ("..%2F..%2Fetc%2Fpasswd", "%2E%2E%2F%2E%2E%2Fetc%2Fpasswd", "..", "A" * 64,
                    "0" * 63 + "/", "0" * 64 + "%00"):
            r = httpx.get(f"{url}/blobs/{raw}", headers=w.auth)
            assert r.status_code in (404, 422), (raw, r.status_code)
            assert b"root:" not in r.content
        r = httpx.get(f"{url}/blobs/../../etc/passwd", headers=w.auth)  # normalised by the client
        assert r.status_code == 404 and b"root:" not in r.content
        r = httpx.get(f"{url}/blobs/{'0' * 64}", headers=w.auth)
        assert r.status_code == 404 and r.json()["field"] == "sha256"


def test_cancel_a_bake(farm, zone):
    (bake,) = submit_zone(farm.url, zone, None, ("ao",))
    with sim(farm.url) as w, submitter(farm.url) as c:
        lease = w.lease(0)
        r = c.post(f"/bakes/{bake['bake_id']}/cancel")
        assert r.status_code == 200 and r.json()["state"] == "cancelled"
        assert w.heartbeat(lease, 1, 2).json()["action"] == "abort"
        assert w.complete(lease).status_code == 409
        assert w.lease(0) is None
        d = c.get(f"/bakes/{bake['bake_id']}").json()
        assert {j["state"] for j in d["jobs_detail"]} == {"cancelled"}
        assert c.post(f"/bakes/{bake['bake_id']}/cancel").status_code == 409
        assert c.post(f"/bakes/{'0' * 32}/cancel").status_code == 404


def test_identical_inputs_are_not_baked_twice(farm, zone):
    (first,) = submit_zone(farm.url, zone, None, ("height",))
    (again,) = submit_zone(farm.url, zone, None, ("height",))
    assert again["bake_id"] == first["bake_id"] and again["deduplicated"]
    (forced,) = submit_zone(farm.url, zone, None, ("height",), force=True)
    assert forced["bake_id"] != first["bake_id"] and not forced["deduplicated"]
    # ao/height do not depend on the time of day; irradiance does
    (irr,) = submit_zone(farm.url, zone, "noon", ("irradiance",))
    (lighter,) = submit_zone(farm.url, zone, "noon", ("irradiance",), quality="final")
    assert irr["bake_id"] != lighter["bake_id"]


def test_sign_off_releases_leases_at_once(farm, zone):
    (bake,) = submit_zone(farm.url, zone, None, ("height",))
    with sim(farm.url, "a") as a, sim(farm.url, "b") as b:
        la = a.lease(0)
        assert a.sign_off().status_code == 204
        lb = b.lease(0)
        assert lb.job["job_id"] == la.job["job_id"]  # released, and not held against a
        assert a.lease_raw(0).status_code == 401  # the session is over


def long_polls_waiting(url: str) -> float:
    """The scheduler's gauge of lease requests in progress (/metrics)."""
    for line in httpx.get(url + "/metrics").text.splitlines():
        if line.startswith("bakefarm_long_polls_waiting "):
            return float(line.split()[1])
    raise AssertionError("/metrics has no bakefarm_long_polls_waiting")


def test_long_poll_waits_and_wakes(farm, zone):
    with sim(farm.url) as w:
        t0 = time.monotonic()
        assert w.lease_raw(0.6).status_code == 204
        took = time.monotonic() - t0
        assert 0.6 * 0.8 - 0.05 <= took <= 0.6 + 5.0  # jitter takes up to 20 % off the wait
        import threading

        got = {}
        th = threading.Thread(target=lambda: got.setdefault("lease", w.lease(20)))
        th.start()
        wait_until(lambda: long_polls_waiting(farm.url) == 1, 60, "the lease request to wait")
        submit_zone(farm.url, zone, None, ("height",))
        th.join(timeout=20)
        assert got.get("lease") is not None


def test_simulated_scheduler_killed_and_restarted_resumes(tmp_path, db_url, zone):
    srv = ServeProcess(tmp_path, db_url, "--lease-seconds", "30").start()
    try:
        (bake,) = submit_zone(srv.url, zone, "noon", ("irradiance",))  # 5 jobs
        w = SimulatedWorker(srv.url, WORKER_TOKEN, "survivor")
        w.register()
        for _ in range(2):
            lease = w.lease(0)
            assert w.complete(lease).status_code == 201
        held = w.lease(0)  # in flight when the scheduler dies
        srv.kill()
        srv.proc = None
        srv.start()  # same data folder and database, maybe another port
        w.http.base_url = srv.url + "/api/v1"
        assert w.heartbeat(held, 3, 8).json()["action"] == "continue"  # the session and lease survived
        assert w.complete(held).status_code == 201
        assert w.run_until_idle(wait=0) == 2
        d = wait_bake(srv.url, bake["bake_id"])
        assert d["state"] == "done", d["message"]
        assert sum(1 for a in d["attempts"] if a["outcome"] == "done") == 5
        w.close()
    finally:
        srv.stop()


def test_a_long_poll_whose_client_left_leases_nothing(farm, zone):
    with sim(farm.url, "gone") as gone, sim(farm.url, "here") as here:
        # a long poll on a raw socket, closed once the server holds it: the client went away
        host, port = farm.url.removeprefix("http://").split(":")
        head = "".join(f"{k}: {v}\r\n" for k, v in gone.auth.items())
        with socket.create_connection((host, int(port))) as conn:
            conn.sendall(f"POST /api/v1/workers/{gone.worker_id}/lease?wait=30 HTTP/1.1\r\nHost: {host}\r\n"
                         f"{head}Content-Length: 0\r\n\r\n".encode())
            wait_until(lambda: long_polls_waiting(farm.url) == 1, 60, "the server to hold the long poll")
        (bake,) = submit_zone(farm.url, zone, None, ("height",))
        # the submission wakes the abandoned long poll: it leases, finds its client gone, releases
        wait_until(lambda: long_polls_waiting(farm.url) == 0, 60, "the abandoned long poll to end")
        d = detail(farm.url, bake["bake_id"])
        assert all(a["worker_id"] != gone.worker_id or a["outcome"] == "released" for a in d["attempts"])
        # nothing held against "gone": every job is still there for anyone, none counted as failed
        assert here.run_until_idle(wait=0) == 4
        assert all(j["failures"] == 0 for j in detail(farm.url, bake["bake_id"])["jobs_detail"])


def test_simulated_three_outages_longer_than_the_lease_charge_nothing(tmp_path, db_url, zone):
    """Row 3: leases kept their absolute expiry through a scheduler outage, so a worker that
    baked on through it got 409 and three outages failed the bake.  Here the scheduler is
    killed (and restarted) or stopped (SIGSTOP) past the lease three times while a worker
    holds a lease: every lease survives, nothing is counted, the result is byte-identical."""
    srv = ServeProcess(tmp_path, db_url, "--lease-seconds", "3", "--heartbeat-interval", "0.5").start()
    try:
        (bake,) = submit_zone(srv.url, zone, "noon", ("irradiance",))  # 5 jobs
        w = SimulatedWorker(srv.url, WORKER_TOKEN, "survivor")
        w.register()
        for outage in ("kill", "stop", "kill"):
            held = w.lease(0)
            assert held is not None
            if outage == "kill":
                srv.kill()
                srv.proc = None
            else:
                srv.proc.send_signal(signal.SIGSTOP)
            # the worker bakes on; the outage lasts past the lease's expiry
            wait_until(lambda held=held: time.time() > lease_expiry(held) + 0.5, 30, "the outage to pass the lease")
            if outage == "kill":
                srv.start()  # same data folder and database, maybe another port
                w.http.base_url = srv.url + "/api/v1"
            else:
                srv.proc.send_signal(signal.SIGCONT)
            r = w.heartbeat(held, 3, 8)
            assert r.status_code == 200 and r.json()["action"] == "continue", (outage, r.status_code, r.text)
            assert w.complete(held).status_code == 201
        assert w.run_until_idle(wait=0) == 2
        d = wait_bake(srv.url, bake["bake_id"])
        assert d["state"] == "done", d["message"]
        assert [j["failures"] for j in d["jobs_detail"]] == [0] * 5
        assert [a["outcome"] for a in d["attempts"]] == ["done"] * 5
        # the same inputs baked without faults give the same bytes
        (again,) = submit_zone(srv.url, zone, "noon", ("irradiance",), force=True)
        assert w.run_until_idle(wait=0) == 5
        d2 = wait_bake(srv.url, again["bake_id"])
        assert d2["state"] == "done", d2["message"]

        def images(x):
            return sorted((o["path"], o["sha256"]) for o in x["outputs"] if o["path"].endswith(".exr"))

        assert images(d) == images(d2) and len(images(d)) >= 2
        w.close()
    finally:
        if srv.proc is not None and srv.proc.poll() is None:
            srv.proc.send_signal(signal.SIGCONT)
        srv.stop()
