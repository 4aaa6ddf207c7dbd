"""Faults and bad input against a real server, simulated workers, SQLite and PostgreSQL."""

from __future__ import annotations

import hashlib
import time

import httpx

from bakefarm.farm_sim import SimulatedWorker, result_exr
from farmkit import (SUBMIT_TOKEN, WORKER_TOKEN, ServeProcess, submit_zone, submitter, wait_bake, wait_until)


def sim(url, name="sim") -> SimulatedWorker:
    w = SimulatedWorker(url, WORKER_TOKEN, name)
    w.register()
    return w


def detail(url, bake_id):
    with submitter(url) as c:
        return c.get(f"/bakes/{bake_id}").json()


def test_simulated_lease_expiry_requeues_and_late_uploads(start_farm, zone):
    farm = start_farm(lease_seconds=1.0, heartbeat_interval_s=0.2)
    (bake,) = submit_zone(farm.url, zone, None, ("height",))  # 4 jobs
    with sim(farm.url, "slow") as a, sim(farm.url, "fast") as b:
        la = a.lease(0)
        job = la.job
        # a never heartbeats: the lease expires and the job goes back to the queue
        wait_until(lambda: detail(farm.url, bake["bake_id"])["progress"]["queued"] == 4, 20, "requeue")
        assert a.heartbeat(la, 1, 2).status_code == 409
        # a is never given that job again; b gets it
        seen = []
        while (l := a.lease(0)) is not None:
            seen.append(l.job["job_id"])
            assert a.complete(l).status_code == 201
        assert job["job_id"] not in seen and len(seen) == 3
        lb = b.lease(0)
        assert lb.job["job_id"] == job["job_id"]
        # a's late upload with other bytes: 409 (the lease is lost, nothing recorded)
        r = a.upload(la, result_exr(job, width=job["tile"]["width"]) + b"junk")
        assert r.status_code in (409, 422)
        r = a.upload(la, result_exr(job))  # valid bytes, but b holds the lease and no result is recorded
        assert r.status_code == 409
        assert b.complete(lb).status_code == 201
        # now a's identical late upload is accepted harmlessly, and not recorded again
        r = a.upload(la, result_exr(job))
        assert r.status_code == 200 and r.json()["sha256"] == hashlib.sha256(result_exr(job)).hexdigest()
        r = a.upload(la, result_exr(job, channels=("Y", "valid", "extra")))
        assert r.status_code == 409
    d = wait_bake(farm.url, bake["bake_id"])
    assert d["state"] == "done"
    mine = [x for x in d["attempts"] if x["job_id"] == job["job_id"]]
    assert [x["outcome"] for x in mine] == ["expired", "done"]
    assert sum(1 for x in d["attempts"] if x["outcome"] == "done") == 4
    m = httpx.get(farm.url + "/metrics").text
    assert 'bakefarm_requeues_total{reason="expired"} 1.0' in m
    assert 'bakefarm_results_total{outcome="identical"} 1.0' in m


def test_simulated_job_failing_everywhere_fails_after_max_attempts(start_farm, zone):
    farm = start_farm(max_attempts=3)
    (bake,) = submit_zone(farm.url, zone, None, ("height",))
    workers = [sim(farm.url, f"w{i}") for i in range(4)]
    target = None
    for i, w in enumerate(workers[:3]):
        lease = w.lease(0)
        target = target or lease.job["job_id"]
        assert lease.job["job_id"] == target  # the same (first) job each time: the others are excluded
        r = w.fail(lease, f"segfault on w{i}", bad_input=(i == 0))
        assert r.status_code == 200
        assert r.json()["state"] == ("failed" if i == 2 else "queued")
    d = wait_bake(farm.url, bake["bake_id"])
    assert d["state"] == "failed"
    for i in range(3):
        assert f"segfault on w{i}" in d["message"]
    assert "failed after 3 attempts" in d["message"] and "bad input: segfault on w0" in d["message"]
    job = next(j for j in d["jobs_detail"] if j["job_id"] == target)
    assert job["state"] == "failed" and job["failures"] == 3
    assert {j["state"] for j in d["jobs_detail"] if j["job_id"] != target} == {"cancelled"}
    assert workers[3].lease(0) is None  # nothing left to do
    for w in workers:
        w.close()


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
    for i, (w, (body, field, why)) in enumerate(zip(ws, cases)):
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
        for (method, path, kw), kind in zip(calls, kinds):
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
                         ({"priority": 0}, "priority"), ({"surprise": 1}, "surprise")):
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
        time.sleep(0.3)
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
        try:
            gone.http.post(f"/workers/{gone.worker_id}/lease", params={"wait": 10}, headers=gone.auth, timeout=0.5)
        except httpx.TimeoutException:
            pass  # the client gives up and closes the connection
        (bake,) = submit_zone(farm.url, zone, None, ("height",))
        time.sleep(0.5)
        d = detail(farm.url, bake["bake_id"])
        assert all(a["worker_id"] != gone.worker_id or a["outcome"] == "released" for a in d["attempts"])
        # nothing held against "gone": every job is still there for anyone, none counted as failed
        assert here.run_until_idle(wait=0) == 4
        assert all(j["failures"] == 0 for j in detail(farm.url, bake["bake_id"])["jobs_detail"])
