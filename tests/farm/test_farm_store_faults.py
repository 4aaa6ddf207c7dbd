"""A full or read-only store (issue 9 row 7) and a scheduler killed mid-assembly (row 9), on
real file systems: each test mounts its own small tmpfs (we run as root) and fills it, or
remounts it read-only.  SQLite and PostgreSQL."""

from __future__ import annotations

import errno
import hashlib
import os
import signal
import subprocess
from pathlib import Path

import httpx
import pytest
from farmkit import WORKER_TOKEN, ServeProcess, submit_zone, submitter, wait_bake, wait_until

from bakefarm_tools.farm_sim import SimulatedWorker, result_exr


class Tmpfs:
    """A tmpfs of ``size`` mounted at ``path`` for one test (unmounted after)."""

    def __init__(self, path: Path, size: str = "8m"):
        self.path = path
        path.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            pytest.fail(f"cannot mount a tmpfs at {path} (the store-full tests need root): {r.stderr}")
        self.filler = path / "filler"

    def fill(self) -> None:
        """Write until the file system says ENOSPC."""
        block = b"\0" * 65536
        with open(self.filler, "ab", buffering=0) as f:
            while True:
                try:
                    f.write(block)
                except OSError as e:
                    assert e.errno == errno.ENOSPC
                    break
        with open(self.filler, "ab", buffering=0) as f:  # the last partial page too
            while True:
                try:
                    f.write(b"\0")
                except OSError:
                    break

    def free(self) -> None:
        self.filler.unlink(missing_ok=True)

    def read_only(self, yes: bool = True) -> None:
        subprocess.run(["mount", "-o", "remount," + ("ro" if yes else "rw"), str(self.path)], check=True)

    def close(self) -> None:
        subprocess.run(["umount", "-l", str(self.path)], capture_output=True)


@pytest.fixture
def tmpfs(tmp_path):
    made = []

    def make(name: str, size: str = "8m") -> Tmpfs:
        t = Tmpfs(tmp_path / name, size)
        made.append(t)
        return t

    yield make
    for t in made:
        t.close()


def sim(url, name="sim") -> SimulatedWorker:
    w = SimulatedWorker(url, WORKER_TOKEN, name)
    w.register()
    return w


def outputs(url, bake_id) -> dict:
    with submitter(url) as c:
        return {o["path"]: o["sha256"] for o in c.get(f"/bakes/{bake_id}").json()["outputs"]}


def test_full_and_read_only_store_answer_507_and_nothing_is_lost(start_farm, zone, tmpfs):
    store = tmpfs("store")
    farm = start_farm(store=str(store.path / "blobs"), health_probe_s=0)
    (bake,) = submit_zone(farm.url, zone, None, ("ao",))
    data = b"a blob that arrives while the disk is full"
    sha = hashlib.sha256(data).hexdigest()
    assert httpx.get(farm.url + "/api/v1/health").status_code == 200
    with sim(farm.url, "w") as w, submitter(farm.url) as c:
        lease = w.lease(0)
        store.fill()
        # a blob upload and a result upload: 507, the store's path named, retry later
        r = c.put(f"/blobs/{sha}", content=data)
        assert r.status_code == 507, r.text
        assert r.json()["detail"].startswith(f"store full: {store.path / 'blobs'}"), r.json()
        assert r.headers["Retry-After"].isdigit()
        r = w.upload(lease, result_exr(lease.job))
        assert r.status_code == 507 and "store full" in r.json()["detail"], r.text
        h = httpx.get(farm.url + "/api/v1/health")
        assert h.status_code == 503 and h.json()["field"] == "store" and "store full" in h.json()["detail"], h.text
        # the job is still this worker's: nothing was recorded, nothing charged
        assert w.heartbeat(lease, 1, 2).status_code == 200
        store.free()
        store.read_only()
        r = c.put(f"/blobs/{sha}", content=data)
        assert r.status_code == 507 and r.json()["detail"].startswith("store read-only: "), r.text
        r = w.upload(lease, result_exr(lease.job))
        assert r.status_code == 507 and "read-only" in r.json()["detail"], r.text
        assert httpx.get(farm.url + "/api/v1/health").json()["field"] == "store"
        store.read_only(False)
        # the disk is back: the same uploads go through
        assert c.put(f"/blobs/{sha}", content=data).status_code == 201
        assert w.upload(lease, result_exr(lease.job)).status_code == 201
        assert httpx.get(farm.url + "/api/v1/health").status_code == 200
        assert w.run_until_idle(wait=0) == 4
    d = wait_bake(farm.url, bake["bake_id"])
    assert d["state"] == "done", d["message"]
    assert not [a for a in d["attempts"] if a["outcome"] != "done"]  # no attempt charged
    assert list((store.path / "blobs" / "tmp").iterdir()) == []


def test_health_names_an_unreachable_database(farm):
    """The database check runs a query: a real engine pointed at a port nobody listens on
    (the farm's own database cannot be taken away from under the other tests)."""
    import socket

    from sqlalchemy import create_engine

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    st = farm.state
    real = st.farm.engine
    st.farm.engine = create_engine(f"postgresql+psycopg://nobody@127.0.0.1:{port}/none",
                                   connect_args={"connect_timeout": 5})
    try:
        h = httpx.get(farm.url + "/api/v1/health", timeout=60)
    finally:
        st.farm.engine = real
    assert h.status_code == 503 and h.json()["field"] == "database", h.text
    assert "database does not answer" in h.json()["detail"]
    assert httpx.get(farm.url + "/api/v1/health").status_code == 200


def test_full_disk_during_assembly_keeps_the_bake_and_retries(start_farm, zone, tmpfs):
    results = tmpfs("results")
    farm = start_farm(results_dir=results.path / "out", assembly_retry_s=0.2, assembly_retry_max_s=1.0)
    (bake,) = submit_zone(farm.url, zone, None, ("ao",))
    with sim(farm.url, "w") as w:
        assert w.run_until_idle(wait=0, max_jobs=4) == 4
        results.fill()
        assert w.run_until_idle(wait=0) == 1
    d = wait_until(lambda: (b := _bake(farm.url, bake["bake_id"]))["message"].startswith("assembly waiting")
                   and b, 60, "the assembly to wait for disk space")
    assert d["state"] == "assembling" and "full" in d["message"] and "retrying in" in d["message"], d["message"]
    assert str(results.path / "out") in d["message"], d["message"]
    assert d["progress"]["done"] == 5
    results.free()
    d = wait_bake(farm.url, bake["bake_id"])
    assert d["state"] == "done", d["message"]
    assert not [p for p in (results.path / "out").iterdir() if p.name.startswith(".")]
    (clean,) = submit_zone(farm.url, zone, None, ("ao",), force=True)
    with sim(farm.url, "clean") as w:
        w.run_until_idle(wait=0)
    assert wait_bake(farm.url, clean["bake_id"])["state"] == "done"
    assert outputs(farm.url, bake["bake_id"]) == outputs(farm.url, clean["bake_id"])


def _bake(url, bake_id) -> dict:
    with submitter(url) as c:
        return c.get(f"/bakes/{bake_id}").json()


def test_resubmit_of_a_failed_bake_reuses_its_done_results(start_farm, zone):
    farm = start_farm(max_attempts=2)
    (bake,) = submit_zone(farm.url, zone, None, ("ao",))
    spare = sim(farm.url, "spare")  # online: the failing job always has someone who may take it
    with sim(farm.url, "a") as a, sim(farm.url, "b") as b:
        doomed = a.lease(0)  # held while b does the other four
        for _ in range(4):
            assert b.complete(b.lease(0)).status_code == 201
        assert a.fail(doomed, "crashed").json()["state"] == "queued"
        again = b.lease(0)
        assert again.job["job_id"] == doomed.job["job_id"]
        assert b.fail(again, "crashed again").json()["state"] == "failed"
    d = _bake(farm.url, bake["bake_id"])
    assert d["state"] == "failed" and d["progress"]["done"] == 4, d
    (again,) = submit_zone(farm.url, zone, None, ("ao",))
    assert again["bake_id"] != bake["bake_id"]
    assert again["progress"]["done"] == 4 and again["progress"]["queued"] == 1, again
    with spare:
        assert spare.run_until_idle(wait=0) == 1  # only the failed job is baked again
    d = wait_bake(farm.url, again["bake_id"])
    assert d["state"] == "done", d["message"]
    assert sum(1 for a in d["attempts"]) == 1


def test_kill_during_assembly_leaves_no_temp_folder(tmp_path, db_url, zone):
    """SIGKILL the scheduler while it assembles -- held there by a blob that is a FIFO nobody
    writes, so the moment is an event, not a guess -- then restart: the interrupted work folder
    is removed and the bake finishes."""
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    server = ServeProcess(tmp_path, db_url, env={"TMPDIR": str(tmpdir)}).start()
    results = tmp_path / "farm" / "results"
    blobs = tmp_path / "farm" / "blobs"
    try:
        (bake,) = submit_zone(server.url, zone, None, ("ao",))
        with sim(server.url, "w") as w:
            first = w.lease(0)
            assert w.complete(first).status_code == 201
            sha = hashlib.sha256(result_exr(first.job)).hexdigest()
            blob = blobs / sha[:2] / sha[2:4] / sha
            keep = blob.read_bytes()
            blob.unlink()
            os.mkfifo(blob)  # the assembly's read of this tile blocks here
            # has() asks is_file(): a FIFO is not a file, so an identical re-upload would be stored
            assert w.run_until_idle(wait=0) == 4
        work = wait_until(lambda: [p for p in results.iterdir() if p.name.startswith(".assembling-")]
                          if results.is_dir() else None, 60, "the assembly to start")
        assert work[0].name == f".assembling-{bake['bake_id']}-{server.proc.pid}"
        server.proc.send_signal(signal.SIGKILL)
        server.proc.wait(30)
        assert work[0].is_dir()  # what a kill leaves
        blob.unlink()
        blob.write_bytes(keep)
        server = ServeProcess(tmp_path, db_url, env={"TMPDIR": str(tmpdir)}).start()
        d = wait_bake(server.url, bake["bake_id"], timeout=120)
        assert d["state"] == "done", d["message"]
        assert not work[0].exists()
        assert [p.name for p in results.iterdir()] == [bake["bake_id"]]
        assert list(tmpdir.iterdir()) == []
    finally:
        server.stop()
