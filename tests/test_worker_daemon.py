"""The real C++ worker daemon (`bakefarm-worker run`) against a protocol *stub* server.

The stub below is not the scheduler: it is a small in-test HTTP server that speaks
docs/protocol.md (register, lease long poll, heartbeat, result, failure, sign-off, blobs),
records every call, and can be told to abort, lose a lease, refuse uploads or go down. It lets
these tests check the worker's side of the contract on its own: flows, spool recovery when the
server is down, SIGTERM and kill -9.

Each fault is driven by the stub at the moment it tests (it goes down when the last input blob
has been served, loses a lease when the upload arrives, ...), never after a sleep: waits have
deadlines only to bound a hang.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import secrets
import signal
import subprocess
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import pytest
from testkit import box, ground, job_document, write_glb

WORKER_TOKEN = "farm-token"
EXR_MAGIC = b"\x76\x2f\x31\x01"



class _QuietServer(ThreadingHTTPServer):
    daemon_threads = True
    handler_errors = 0

    def handle_error(self, request, client_address):
        # a worker killed mid-request lands here; the default prints a trace to sys.stderr from
        # this thread, into whichever test (of any module on this xdist process) captures it then
        self.handler_errors += 1

class ProtocolStub:
    """A protocol stub server: in-memory state, one thread per request, HTTP/1.0 (one request
    per connection, so stopping it really makes the port refuse connections)."""

    def __init__(self, heartbeat_interval=0.2, lease_seconds=5.0):
        self.heartbeat_interval = heartbeat_interval
        self.lease_seconds = lease_seconds
        self.lock = threading.Condition()
        self.port = 0
        self.httpd = None
        self.jobs: list[dict] = []          # queue of job documents (geometry by hash)
        self.blobs: dict[str, bytes] = {}
        self.sessions: dict[str, str] = {}  # session token -> worker id
        self.registrations: list[dict] = []
        self.leases: dict[str, dict] = {}   # lease id -> {job, worker_id}
        self.heartbeats: list[dict] = []
        self.results: dict[str, dict] = {}  # lease id -> {sha256, bytes, worker_id}
        self.failures: list[dict] = []
        self.sign_offs: list[str] = []
        self.lease_answers = 0  # long polls answered (200 or 204)
        self.lease_answers_at_sign_off: list[int] = []
        self.downloads: list[str] = []
        self.calls: list[tuple[str, str, str]] = []  # (method, path, worker id or "")
        self.abort_leases: set[str] = set()  # heartbeat answers "abort"
        self.lost_leases: set[str] = set()   # heartbeat and upload answer 409
        self.upload_status: int | None = None  # e.g. 503: refuse every upload
        self.upload_retry_after: str | None = None  # sent with upload_status
        self.refusals_left: int | None = None  # refuse only this many uploads, then accept
        # What the stub does when an upload arrives, before answering (one entry per upload):
        # "hang up" (no answer), "go down" (no answer, and the port closes), "lose" (the lease
        # is lost, then the upload is hung up on), "abort" (heartbeats answer abort, hang up).
        self.upload_faults: list[str] = []
        self.late_results_ok = False    # a lost lease's result is still recorded (job still queued)
        self.down_after_inputs = False  # go down once every input blob of a lease was served
        self.started = 0                # start() calls: the test restarts it on the same port
        self.start()

    # -- control --------------------------------------------------------------------------
    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self):
        stub = self

        class Handler(StubHandler):
            pass

        Handler.stub = stub
        self.httpd = _QuietServer(("127.0.0.1", self.port), Handler)
        self.port = self.httpd.server_address[1]
        threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
        with self.lock:
            self.started += 1
            self.up = True
            self.lock.notify_all()

    def stop(self):
        """The server goes down: the port refuses connections until start()."""
        self.httpd.shutdown()
        self.httpd.server_close()
        with self.lock:
            self.up = False
            self.lock.notify_all()

    def wait(self, predicate, timeout=60.0, what="condition"):
        """Waits (on the stub's own events) until predicate() holds under the stub's lock; the
        deadline only bounds a hang."""
        with self.lock:
            if not self.lock.wait_for(predicate, timeout):
                raise AssertionError(f"timed out waiting for {what}")

    def calls_to(self, path_end: str) -> list[tuple[str, str, str]]:
        with self.lock:
            return [c for c in self.calls if c[1].endswith(path_end)]

    def add_job(self, job: dict):
        with self.lock:
            self.jobs.append(job)
            self.lock.notify_all()

    def add_blob(self, data: bytes) -> str:
        sha = hashlib.sha256(data).hexdigest()
        self.blobs[sha] = data
        return sha

    def inputs_served(self) -> bool:
        """Every blob of every leased job has been served."""
        with self.lock:
            wanted = {g["sha256"] for lease in self.leases.values() for g in lease["job"]["zone"]["geometry"]}
            return wanted <= set(self.downloads)


class StubHandler(BaseHTTPRequestHandler):
    stub: ProtocolStub

    def log_message(self, *args):  # quiet
        pass

    def answer(self, status: int, body=None, raw: bytes | None = None):
        data = raw if raw is not None else (b"" if body is None else json.dumps(body).encode())
        self.send_response(status)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Content-Type", "application/octet-stream" if raw is not None else "application/json")
        self.end_headers()
        self.wfile.write(data)

    def body(self) -> bytes:
        return self.rfile.read(int(self.headers.get("Content-Length") or 0))

    def session(self) -> str | None:
        auth = self.headers.get("Authorization", "")
        if not auth.startswith("Bearer "):
            return None
        return self.stub.sessions.get(auth[len("Bearer "):])

    def do_GET(self):
        self.route("GET")

    def do_POST(self):
        self.route("POST")

    def do_PUT(self):
        self.route("PUT")

    def route(self, method: str):
        stub = self.stub
        url = urlparse(self.path)
        path = url.path
        worker = self.session()
        with stub.lock:
            stub.calls.append((method, path, worker or ""))
            stub.lock.notify_all()
        if method == "POST" and path == "/api/v1/workers/register":
            return self.register()
        if worker is None:
            return self.answer(401, {"detail": "missing or unknown credentials"})
        if m := re.fullmatch(r"/api/v1/workers/([^/]+)/lease", path):
            if m[1] != worker:
                return self.answer(403, {"detail": "not your worker"})
            return self.lease(worker, float(parse_qs(url.query).get("wait", ["1"])[0]))
        if m := re.fullmatch(r"/api/v1/workers/([^/]+)/sign-off", path):
            with stub.lock:
                stub.sign_offs.append(worker)
                stub.lease_answers_at_sign_off.append(stub.lease_answers)
            return self.answer(204)
        if m := re.fullmatch(r"/api/v1/leases/([^/]+)/(heartbeat|result|failure)", path):
            lease = stub.leases.get(m[1])
            if lease is None:
                return self.answer(404, {"detail": "unknown lease"})
            if lease["worker_id"] != worker:
                return self.answer(403, {"detail": "another worker's lease"})
            return getattr(self, m[2])(m[1])
        if m := re.fullmatch(r"/api/v1/blobs/([^/]+)", path):
            if not re.fullmatch(r"[0-9a-f]{64}", m[1]):
                return self.answer(422, {"detail": "sha256"})
            with stub.lock:
                stub.downloads.append(m[1])
            if m[1] not in stub.blobs:
                return self.answer(404, {"detail": "unknown blob"})
            self.answer(200, raw=stub.blobs[m[1]])
            self.wfile.flush()
            if stub.down_after_inputs and stub.inputs_served():
                stub.down_after_inputs = False
                stub.stop()  # the answer is on its way; the next call finds nobody
            return None
        return self.answer(404, {"detail": f"no route {method} {path}"})

    def register(self):
        if self.headers.get("Authorization") != f"Bearer {WORKER_TOKEN}":
            return self.answer(401, {"detail": "bad worker token"})
        doc = json.loads(self.body())
        with self.stub.lock:
            n = len(self.stub.registrations) + 1
            worker_id, token = f"w{n}", f"session-{n}-{secrets.token_hex(8)}"
            self.stub.sessions[token] = worker_id
            self.stub.registrations.append({**doc, "worker_id": worker_id})
        self.answer(201, {"worker_id": worker_id, "session_token": token,
                          "heartbeat_interval_s": self.stub.heartbeat_interval,
                          "lease_seconds": self.stub.lease_seconds})

    def lease(self, worker: str, wait: float):
        stub = self.stub
        deadline = time.monotonic() + min(wait, 60)
        with stub.lock:
            while not stub.jobs and time.monotonic() < deadline:
                stub.lock.wait(deadline - time.monotonic())
            if not stub.jobs:
                stub.lease_answers += 1
                return self.answer(204)
            job = stub.jobs.pop(0)
            stub.lease_answers += 1
            lease_id = f"L{len(stub.leases) + 1}"
            stub.leases[lease_id] = {"job": job, "worker_id": worker}
            stub.lock.notify_all()
        self.answer(200, {"lease_id": lease_id, "lease_expiry": "2099-01-01T00:00:00Z", "job": job})

    def heartbeat(self, lease_id: str):
        doc = json.loads(self.body())
        stub = self.stub
        with stub.lock:
            lost = lease_id in stub.lost_leases
            action = "abort" if lease_id in stub.abort_leases else "continue"
            stub.heartbeats.append({"lease_id": lease_id, **doc, "answer": 409 if lost else action})
            stub.lock.notify_all()
        if lost:
            return self.answer(409, {"detail": "lease lost"})
        self.answer(200, {"action": action, "lease_expiry": "2099-01-01T00:00:00Z"})

    def result(self, lease_id: str):
        data = self.body()
        stub = self.stub
        with stub.lock:
            fault = stub.upload_faults.pop(0) if stub.upload_faults else None
            if fault == "lose":
                stub.lost_leases.add(lease_id)
            elif fault == "abort":
                stub.abort_leases.add(lease_id)
        if fault == "go down":
            stub.stop()
        if fault:
            return None  # no answer: the connection closes
        if stub.upload_status and stub.refusals_left != 0:
            if stub.refusals_left is not None:
                stub.refusals_left -= 1
            self.send_response(stub.upload_status)
            data = json.dumps({"detail": "stub refuses uploads: result store full (0 bytes free)"}).encode()
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Content-Type", "application/json")
            if stub.upload_retry_after is not None:
                self.send_header("Retry-After", stub.upload_retry_after)
            self.end_headers()
            self.wfile.write(data)
            return None
        sha = hashlib.sha256(data).hexdigest()
        if self.headers.get("X-Content-SHA256") != sha:
            return self.answer(422, {"detail": "X-Content-SHA256 does not match the body"})
        if not data.startswith(EXR_MAGIC):
            return self.answer(422, {"detail": "not an EXR"})
        with stub.lock:
            recorded = stub.results.get(lease_id)
            if recorded and recorded["sha256"] == sha:
                return self.answer(200, {"sha256": sha})
            if lease_id in stub.lost_leases and not stub.late_results_ok:
                return self.answer(409, {"detail": "lease lost"})
            stub.results[lease_id] = {"sha256": sha, "bytes": data, "worker_id": self.session()}
            stub.lock.notify_all()
        self.answer(201, {"sha256": sha})

    def failure(self, lease_id: str):
        doc = json.loads(self.body())
        with self.stub.lock:
            self.stub.failures.append({"lease_id": lease_id, **doc})
            self.stub.lock.notify_all()
        self.answer(200, {})


# -- helpers --------------------------------------------------------------------------------

def wait_for(predicate, timeout=60.0, what="condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


class Daemon:
    """One `bakefarm-worker run` process; its JSON log lines go to a file. The worker token goes
    in the environment (as `bakefarm worker` passes it), a token file, or on the command line."""

    def __init__(self, worker: Path, stub: ProtocolStub, cache: Path, log: Path, *extra: str,
                 token=WORKER_TOKEN, token_via="env"):
        self.log_path = log
        self.log_file = open(log, "ab")
        env = {k: v for k, v in os.environ.items() if k != "BAKEFARM_WORKER_TOKEN"}
        token_args: list[str] = []
        if token_via == "env":
            env["BAKEFARM_WORKER_TOKEN"] = token
        elif token_via == "file":
            path = log.with_suffix(".token")
            path.touch(mode=0o600)
            path.write_text(token + "\n")
            token_args = ["--token-file", str(path)]
        else:
            token_args = ["--token", token]
        self.proc = subprocess.Popen(
            [str(worker), "run", "--server", stub.url, *token_args, "--cache", str(cache),
             "--name", "test-worker", "--wait", "1", "--backoff-initial", "0.1", "--backoff-max", "0.4",
             *extra],
            stdout=subprocess.DEVNULL, stderr=self.log_file, env=env)

    def lines(self) -> list[dict]:
        out = []
        for line in self.log_path.read_text().splitlines():
            if line.startswith("{"):
                out.append(json.loads(line))
        return out

    def logged(self, msg: str) -> bool:
        return any(line["msg"] == msg for line in self.lines())

    def wait(self, timeout=60.0) -> int:
        try:
            return self.proc.wait(timeout)
        finally:
            self.log_file.close()

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.log_file.close()


@pytest.fixture
def stub():
    s = ProtocolStub()
    yield s
    try:
        s.stop()
    except Exception:
        pass


@pytest.fixture
def daemons():
    started: list[Daemon] = []
    yield started
    for d in started:
        d.kill()


def city(tmp: Path) -> Path:
    """A ground and one tall box: bakes take long enough to be watched."""
    gp, gi = ground(100)
    bp, bi = box((-4, 0, -4), (4, 12, 4))
    return write_glb(tmp / "city.glb", list(gp) + list(bp), list(gi) + [i + len(gp) for i in bi])


def farm_job(stub: ProtocolStub, geometry: Path, job_id: str, resolution=16, samples=8, **kw) -> tuple[dict, dict]:
    """(the leased job with geometry by hash, the same job with local paths)."""
    local = job_document([geometry], resolution=resolution, samples=samples, **kw)
    local["job_id"] = job_id
    leased = json.loads(json.dumps(local))
    sha = stub.add_blob(geometry.read_bytes())
    leased["zone"]["geometry"] = [{"name": geometry.name, "sha256": sha}]
    return leased, local


def start(worker, stub, tmp_path, daemons, *extra, cache="cache", log="daemon.log", **kw) -> Daemon:
    d = Daemon(worker, stub, tmp_path / cache, tmp_path / log, *extra, **kw)
    daemons.append(d)
    return d


def spool_files(cache: Path) -> list[str]:
    spool = cache / "spool"
    return sorted(p.name for p in spool.iterdir() if p.is_file()) if spool.exists() else []


# -- tests ----------------------------------------------------------------------------------

def test_register_lease_heartbeat_upload_sign_off(worker, stub, daemons, tmp_path):
    geometry = city(tmp_path)
    leased, local = farm_job(stub, geometry, "city-irr-L0", resolution=64, samples=1024)
    stub.add_job(leased)
    d = start(worker, stub, tmp_path, daemons, "--once")
    assert d.wait(300) == 0, d.log_path.read_text()  # bounds a hang on a loaded machine

    reg = stub.registrations[0]
    assert reg["name"] == "test-worker" and reg["hostname"] and reg["version"] and reg["threads"] >= 1
    assert stub.downloads == [leased["zone"]["geometry"][0]["sha256"]]
    assert list(stub.results) == ["L1"]
    assert stub.failures == [] and stub.sign_offs == ["w1"]
    beats = [h for h in stub.heartbeats if h["lease_id"] == "L1"]
    assert beats and all(h["total"] == 64 and 0 <= h["done"] <= 64 for h in beats)
    # Every call after registration carried the session, in protocol order.
    kinds = [path.rsplit("/", 1)[-1] for method, path, w in stub.calls if path != "/api/v1/workers/register"]
    assert all(w == "w1" for method, path, w in stub.calls if path != "/api/v1/workers/register")
    sha = leased["zone"]["geometry"][0]["sha256"]
    assert kinds[:2] == ["lease", sha] and kinds.count("result") == 1 and kinds[-1] == "sign-off"
    assert set(kinds[2:-1]) == {"heartbeat", "result"}

    # The farm path gives the bytes of a local bake of the same job.
    job_path = tmp_path / "local.json"
    job_path.write_text(json.dumps(local))
    subprocess.run([str(worker), "bake", "--job", str(job_path), "--out", str(tmp_path / "local.exr")],
                   check=True, capture_output=True)
    assert stub.results["L1"]["bytes"] == (tmp_path / "local.exr").read_bytes()

    # Zone files laid out by geometry hash; the spool is empty once the server has the result.
    cache = tmp_path / "cache"
    laid_out = list((cache / "zones").glob("*/city.glb"))
    assert len(laid_out) == 1 and laid_out[0].read_bytes() == geometry.read_bytes()
    assert spool_files(cache) == []
    # Structured logs: JSON lines with the worker and job ids.
    lines = d.lines()
    uploaded = [line for line in lines if line["msg"] == "uploaded"]
    assert uploaded and uploaded[0]["worker_id"] == "w1" and uploaded[0]["job_id"] == "city-irr-L0"
    assert uploaded[0]["lease_id"] == "L1"


def test_loops_and_keeps_blobs_and_scene_across_jobs(worker, stub, daemons, tmp_path):
    geometry = city(tmp_path)
    for k in range(3):
        stub.add_job(farm_job(stub, geometry, f"job-{k}", level=k % 2)[0])
    d = start(worker, stub, tmp_path, daemons)
    wait_for(lambda: len(stub.results) == 3, what="three results")
    d.proc.send_signal(signal.SIGTERM)
    assert d.wait() == 0
    assert len(stub.downloads) == 1  # one download for three jobs of one zone
    msgs = [line["msg"] for line in d.lines()]
    assert msgs.count("scene loaded") == 1 and msgs.count("scene reused") == 2
    assert stub.sign_offs == ["w1"]


def test_failures_are_reported_with_bad_input_flag(worker, stub, daemons, tmp_path):
    geometry = city(tmp_path)
    evil, _ = farm_job(stub, geometry, "evil-name")
    evil["zone"]["geometry"][0]["name"] = "../../etc/passwd"
    broken = tmp_path / "broken.glb"
    broken.write_bytes(b"glTF\x02\x00\x00\x00garbage")
    malformed, _ = farm_job(stub, broken, "malformed")
    missing, _ = farm_job(stub, geometry, "missing-blob")
    missing["zone"]["geometry"][0]["sha256"] = "0" * 64  # not in the store: 404
    bad_field, _ = farm_job(stub, geometry, "bad-field", resolution=12)
    for job in (evil, malformed, missing, bad_field):
        stub.add_job(job)
    d = start(worker, stub, tmp_path, daemons)
    wait_for(lambda: len(stub.failures) == 4, what="four failure reports")
    d.proc.send_signal(signal.SIGTERM)
    assert d.wait() == 0
    by_lease = {f["lease_id"]: f for f in stub.failures}
    assert by_lease["L1"]["bad_input"] is True and "zone.geometry[0].name" in by_lease["L1"]["message"]
    assert by_lease["L2"]["bad_input"] is True and "broken.glb" in by_lease["L2"]["message"]
    assert by_lease["L3"]["bad_input"] is False and "0" * 64 in by_lease["L3"]["message"]
    assert by_lease["L4"]["bad_input"] is True and "zone.resolution" in by_lease["L4"]["message"]
    assert stub.results == {}
    assert not any(p.name == "passwd" for p in (tmp_path / "cache").rglob("*"))
    failed = [line for line in d.lines() if line["msg"] == "job failed"]
    assert {line["job_id"] for line in failed} == {"evil-name", "malformed", "missing-blob", "bad-field"}


@pytest.mark.parametrize("how", ["abort", "lost"])
def test_abort_or_lost_lease_stops_the_bake(worker, stub, daemons, tmp_path, how):
    geometry = city(tmp_path)
    (stub.abort_leases if how == "abort" else stub.lost_leases).add("L1")
    stub.add_job(farm_job(stub, geometry, "long", resolution=256, samples=1024)[0])  # ~30 s of work
    stub.add_job(farm_job(stub, geometry, "next")[0])
    d = start(worker, stub, tmp_path, daemons)
    wait_for(lambda: "L2" in stub.results, what="the next job's result")
    d.proc.send_signal(signal.SIGTERM)
    assert d.wait() == 0
    assert "L1" not in stub.results and stub.failures == []  # dropped, not failed
    stopped = [line for line in d.lines() if line["msg"] == "job stopped"]
    assert stopped and stopped[0]["job_id"] == "long"
    # The long bake was stopped, not finished: it never reached "baked", and L1's last
    # reported progress is short of its 256 rows.
    assert not any(line["msg"] == "baked" and line.get("job_id") == "long" for line in d.lines())
    assert max(h["done"] for h in stub.heartbeats if h["lease_id"] == "L1") < 256


def upload_retries(d: Daemon, msg="server unreachable, retrying") -> list[dict]:
    return [line for line in d.lines() if line["msg"] == msg and line.get("call") == "upload"]


def test_server_down_then_up_keeps_the_result(worker, stub, daemons, tmp_path):
    geometry = city(tmp_path)
    stub.add_job(farm_job(stub, geometry, "survivor", resolution=128, samples=128)[0])
    stub.down_after_inputs = True  # down while the worker bakes: heartbeats and the upload find nobody
    d = start(worker, stub, tmp_path, daemons, "--once")
    stub.wait(lambda: not stub.up, what="the stub to go down after serving the inputs")
    wait_for(lambda: d.logged("baked"), what="the bake to finish")
    wait_for(lambda: upload_retries(d), what="upload retries")
    cache = tmp_path / "cache"
    assert [n for n in spool_files(cache) if n.endswith((".exr", ".json"))] == ["L1.exr", "L1.json"]
    assert stub.calls_to("/result") == []  # nothing reached the server while it was down
    stub.start()  # back on the same port
    assert d.wait() == 0
    assert "L1" in stub.results and stub.sign_offs == ["w1"]
    assert spool_files(cache) == []


# A back-off far longer than any deadline here: the worker may only leave it on an event.
LONG_BACKOFF = ("--backoff-initial", "600", "--backoff-max", "600")


def test_upload_is_retried_at_once_when_the_server_is_back(worker, stub, daemons, tmp_path):
    """The scheduler goes down as the upload arrives and comes back: the next answered heartbeat
    ends the upload's back-off (600 s here), the result goes up with one more attempt."""
    geometry = city(tmp_path)
    stub.add_job(farm_job(stub, geometry, "restart", resolution=32, samples=16)[0])
    stub.upload_faults = ["go down"]
    d = start(worker, stub, tmp_path, daemons, "--once", *LONG_BACKOFF)
    stub.wait(lambda: not stub.up, what="the stub to go down on the upload")
    wait_for(lambda: upload_retries(d), what="the upload's back-off")
    assert upload_retries(d)[0]["retry_in_s"] >= 300
    stub.start()
    wait_for(lambda: "L1" in stub.results, what="the upload after the restart")
    assert d.wait() == 0
    assert len(stub.calls_to("/L1/result")) == 2  # the refused one, and one at once after contact
    after_restart = [line for line in d.lines() if line["msg"] == "uploaded"]
    assert after_restart and after_restart[0]["lease_id"] == "L1"
    assert spool_files(tmp_path / "cache") == []


@pytest.mark.parametrize("how", ["lose", "lose, job still queued", "abort"])
def test_lease_lost_during_the_upload_back_off_drops_it_and_leases_again(worker, stub, daemons, tmp_path, how):
    """The upload gets no answer (the worker backs off for 600 s), then the heartbeat says the
    lease is gone (409) or asks to abort: the worker ends the back-off at once, tries the upload
    once more after a 409 (the server takes a late result while nobody else has the job), drops
    its spooled result and leases the next job."""
    geometry = city(tmp_path)
    stub.add_job(farm_job(stub, geometry, "orphan", resolution=32, samples=16)[0])
    stub.add_job(farm_job(stub, geometry, "next", resolution=16, samples=8)[0])
    stub.upload_faults = [how.split(",")[0]]
    stub.late_results_ok = how == "lose, job still queued"
    d = start(worker, stub, tmp_path, daemons, *LONG_BACKOFF)
    stub.wait(lambda: "L2" in stub.results, what="the next job's result")
    d.proc.send_signal(signal.SIGTERM)
    assert d.wait() == 0
    # No back-off was waited out: after "abort" no more tries, after 409 exactly one.
    assert len(stub.calls_to("/L1/result")) == (1 if how == "abort" else 2)
    assert ("L1" in stub.results) == (how == "lose, job still queued") and stub.failures == []
    dropped = [line for line in d.lines() if line["msg"].startswith("upload dropped")]
    assert [line["lease_id"] for line in dropped] == ["L1"]
    # One heartbeat carried the news; the worker did not beat a lost lease after it.
    answers = [h["answer"] for h in stub.heartbeats if h["lease_id"] == "L1"]
    assert answers.count("abort" if how == "abort" else 409) == 1 and answers[-1] != "continue"
    assert not any(n.startswith("L1") for n in spool_files(tmp_path / "cache"))
    assert stub.sign_offs == ["w1"]


@pytest.mark.parametrize("status", [503, 507])
def test_full_store_answer_is_retried_after_retry_after(worker, stub, daemons, tmp_path, status):
    """The server answers but cannot store results (503/507 with Retry-After): the worker logs
    the server's message, waits the delay it asked for (longer than the test back-off of 0.4 s)
    and the result goes up once the store has room."""
    geometry = city(tmp_path)
    stub.add_job(farm_job(stub, geometry, "full", resolution=16, samples=8)[0])
    stub.upload_status, stub.upload_retry_after, stub.refusals_left = status, "1", 2
    d = start(worker, stub, tmp_path, daemons, "--once")
    assert d.wait() == 0
    assert "L1" in stub.results and len(stub.calls_to("/L1/result")) == 3
    busy = upload_retries(d, "server busy, retrying when it asked")
    assert len(busy) == 2
    for line in busy:
        assert line["status"] == status and "result store full" in line["error"]
        assert 1.0 <= line["retry_in_s"] <= 1.1
    assert upload_retries(d) == []  # never "server unreachable": it answered


@pytest.mark.parametrize("stop", ["kill -9", "SIGTERM"])
def test_spooled_result_is_uploaded_first_after_a_restart(worker, stub, daemons, tmp_path, stop):
    geometry = city(tmp_path)
    stub.add_job(farm_job(stub, geometry, "spooled", resolution=32, samples=16)[0])
    stub.upload_status = 503  # the server answers, but cannot take results now
    d1 = start(worker, stub, tmp_path, daemons, "--grace", "1", log="first.log")
    wait_for(lambda: upload_retries(d1, "server error, retrying"), what="upload retries")
    if stop == "kill -9":  # dies with a finished result on disk
        d1.proc.kill()
        d1.wait()
    else:  # gives up the upload when the grace period ends, keeps the result and its session
        d1.proc.send_signal(signal.SIGTERM)
        assert d1.wait() == 0
        assert stub.sign_offs == []
        assert d1.logged("not signing off: a finished result is still spooled for the next start")
    cache = tmp_path / "cache"
    assert "L1.exr" in spool_files(cache) and "L1.json" in spool_files(cache)
    assert (cache / "spool" / "L1.json").stat().st_mode & 0o077 == 0  # it holds the session token
    assert stub.results == {}

    stub.upload_status = None
    stub.add_job(farm_job(stub, geometry, "after-restart")[0])
    d2 = start(worker, stub, tmp_path, daemons, log="second.log")
    wait_for(lambda: "L2" in stub.results, what="the next job")
    d2.proc.send_signal(signal.SIGTERM)
    assert d2.wait() == 0
    # The old lease's result went up with the session that held it, before any new lease.
    assert stub.results["L1"]["worker_id"] == "w1"
    last_upload = max(i for i, c in enumerate(stub.calls) if c[1] == "/api/v1/leases/L1/result")
    first_lease = min(i for i, c in enumerate(stub.calls) if c[2] == "w2" and c[1].endswith("/lease"))
    assert last_upload < first_lease
    assert spool_files(cache) == []
    assert len(stub.downloads) == 1  # the restart reused the cached blob


def test_sigterm_finishes_a_job_that_ends_within_the_grace_period(worker, stub, daemons, tmp_path):
    geometry = city(tmp_path)
    stub.add_job(farm_job(stub, geometry, "short", resolution=128, samples=256)[0])  # ~2 s idle
    # A grace period no load can make this job outlast: the decision must be "finish".
    d = start(worker, stub, tmp_path, daemons, "--grace", "3000")
    wait_for(lambda: any(h["done"] > 0 for h in stub.heartbeats), what="progress")
    d.proc.send_signal(signal.SIGTERM)
    assert d.wait(300) == 0
    assert "L1" in stub.results and stub.sign_offs == ["w1"] and stub.failures == []
    assert d.logged("shutdown requested")


def test_sigterm_signs_off_when_the_job_would_outlast_the_grace_period(worker, stub, daemons, tmp_path):
    geometry = city(tmp_path)
    stub.add_job(farm_job(stub, geometry, "long", resolution=256, samples=1024)[0])  # ~30 s
    d = start(worker, stub, tmp_path, daemons, "--grace", "3")
    wait_for(lambda: any(h["done"] > 0 for h in stub.heartbeats), what="progress")
    d.proc.send_signal(signal.SIGTERM)
    assert d.wait() == 0
    # Stopped, not finished: no result, and the last progress is short of the 256 rows.
    assert stub.results == {} and stub.failures == [] and stub.sign_offs == ["w1"]
    assert max(h["done"] for h in stub.heartbeats) < 256
    assert spool_files(tmp_path / "cache") == []


def test_sigterm_while_idle_signs_off_at_once(worker, stub, daemons, tmp_path):
    d = start(worker, stub, tmp_path, daemons, "--wait", "30")
    wait_for(lambda: any(p.endswith("/lease") for m, p, w in stub.calls), what="a long poll")
    d.proc.send_signal(signal.SIGTERM)
    assert d.wait() == 0
    assert stub.sign_offs == ["w1"]
    # The long poll was interrupted, not waited out: the stub had not answered it yet.
    assert stub.lease_answers_at_sign_off == [0]


def test_kill_9_mid_bake_leaves_no_half_result(worker, stub, daemons, tmp_path):
    geometry = city(tmp_path)
    stub.add_job(farm_job(stub, geometry, "killed", resolution=256, samples=1024)[0])
    d1 = start(worker, stub, tmp_path, daemons, log="first.log")
    wait_for(lambda: any(h["done"] > 0 for h in stub.heartbeats), what="progress")
    d1.proc.kill()
    d1.wait()
    cache = tmp_path / "cache"
    assert not any(n.endswith(".json") for n in spool_files(cache))  # nothing that looks finished
    # A new daemon on the same cache works normally (and needs no download).
    stub.add_job(farm_job(stub, geometry, "next")[0])
    d2 = start(worker, stub, tmp_path, daemons, "--once", log="second.log")
    assert d2.wait() == 0
    assert list(stub.results) == ["L2"] and len(stub.downloads) == 1


def test_server_unreachable_at_start_then_registers(worker, stub, daemons, tmp_path):
    stub.stop()
    d = start(worker, stub, tmp_path, daemons)
    wait_for(lambda: any(line.get("call") == "register" for line in d.lines()), what="register retries")
    stub.start()
    wait_for(lambda: stub.registrations, what="registration")
    d.proc.send_signal(signal.SIGTERM)
    assert d.wait() == 0


def test_wrong_worker_token_exits_2(worker, stub, daemons, tmp_path):
    d = start(worker, stub, tmp_path, daemons, token="wrong")
    assert d.wait() == 2
    assert any("worker token" in line["msg"] for line in d.lines())


def test_run_help_and_bad_command_line(worker):
    out = subprocess.run([str(worker), "run", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "usage: bakefarm-worker run" in out.stdout
    out = subprocess.run([str(worker), "run", "--token", "t"], capture_output=True, text=True,
                         env={**os.environ, "BAKEFARM_WORKER_TOKEN": ""})
    assert out.returncode == 2 and "--server" in out.stderr


@pytest.mark.parametrize("token_via", ["env", "file", "argv"])
def test_tokens_stay_out_of_the_process_list_and_the_logs(worker, stub, daemons, tmp_path, token_via):
    """The worker token comes from BAKEFARM_WORKER_TOKEN or a 0600 --token-file; --token still
    works, with a warning, and is blanked in argv once read. No log line carries the worker token
    or the session token, also when calls fail (an upload refused, the server down)."""
    geometry = city(tmp_path)
    stub.add_job(farm_job(stub, geometry, "secret", resolution=16, samples=8)[0])
    stub.upload_status, stub.refusals_left = 503, 1
    d = start(worker, stub, tmp_path, daemons, token_via=token_via)
    stub.wait(lambda: "L1" in stub.results, what="the result")
    cmdline = Path(f"/proc/{d.proc.pid}/cmdline").read_bytes()
    assert WORKER_TOKEN.encode() not in cmdline
    stub.stop()
    wait_for(lambda: any(line["msg"] == "server unreachable, retrying" for line in d.lines()), what="lease retries")
    d.proc.send_signal(signal.SIGTERM)
    assert d.wait() == 0
    assert len(stub.registrations) == 1  # the token it was given was accepted
    text = d.log_path.read_text()
    [session] = list(stub.sessions)
    assert WORKER_TOKEN not in text and session not in text
    assert d.logged("--token puts the worker token in the process list, where every user of this machine can "
                    "read it; pass it in BAKEFARM_WORKER_TOKEN or --token-file instead") == (token_via == "argv")


def test_token_file_errors_name_the_file(worker, tmp_path):
    empty = tmp_path / "empty.token"
    empty.write_text("\n")
    for path, why in ((tmp_path / "nowhere.token", "cannot read"), (empty, "holds no token")):
        out = subprocess.run([str(worker), "run", "--server", "http://127.0.0.1:1", "--token-file", str(path)],
                             capture_output=True, text=True, env={**os.environ, "BAKEFARM_WORKER_TOKEN": ""})
        assert out.returncode == 2 and str(path) in out.stderr and why in out.stderr, out.stderr
