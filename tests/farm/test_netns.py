"""Hosts with their own addresses (tests/farm/netnskit.py): the database and the blob store
(PostgreSQL, SeaweedFS's S3 gateway) on one host, the scheduler on another, three real C++
workers on three more, each in its own network namespace on a bridge (10.231.<k>.0/24).  A
zone is baked across them; one worker's cable is pulled while it bakes a leased job: its lease
expires, the job is baked again elsewhere, and the result is byte-identical to ``bakefarm
bake``.  When the cable is back the worker's late upload is refused (409) or identical, and no
job is counted twice.

Skips, saying why, where network namespaces cannot be made (not root).  The namespaces and
what runs in them are removed even when the test fails.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import httpx
import pytest
from farmkit import BAKEFARM, PG_BIN, SUBMIT_TOKEN, WORKER_TOKEN, json_lines, submit_zone, wait_until
from netnskit import Host, Network, unavailable
from s3kit import CREDENTIALS, SeaweedS3
from test_farm_e2e import assert_same_as_local, small_harbour

REPO = Path(__file__).resolve().parents[2]
LEASE_S = 4.0
SAMPLES = 256


def _worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


class PostgresOn:
    """Debian's PostgreSQL on a host of the test network (listening on its address only)."""

    def __init__(self, host: Host):
        self.host = host
        self.dir = Path(tempfile.mkdtemp(prefix="bakefarm-netns-pg-"))
        shutil.chown(self.dir, "postgres", "postgres")
        data, sock = self.dir / "data", self.dir / "sock"
        as_pg = ["runuser", "-u", "postgres", "--"]
        self._ok(subprocess.run([*as_pg, str(PG_BIN / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust",
                                 "-E", "UTF8", "--no-sync", "--no-instructions"], capture_output=True, text=True))
        with open(data / "pg_hba.conf", "a") as f:
            f.write("host all all 10.231.0.0/16 trust\n")
        self._ok(subprocess.run([*as_pg, "mkdir", "-p", str(sock)], capture_output=True, text=True))
        opts = (f"-p 5432 -k {sock} -c listen_addresses={host.addr} -c fsync=off -c synchronous_commit=off "
                "-c full_page_writes=off -c max_connections=100")
        self._ok(host.run([*as_pg, str(PG_BIN / "pg_ctl"), "-D", str(data), "-o", opts, "-l", str(self.dir / "log"),
                           "-w", "-t", "60", "start"]))
        import psycopg

        with psycopg.connect(f"host={host.addr} port=5432 user=postgres dbname=postgres", autocommit=True) as c:
            c.execute('CREATE DATABASE "farm"')
        self.url = f"postgresql+psycopg://postgres@{host.addr}:5432/farm"

    @staticmethod
    def _ok(r: subprocess.CompletedProcess) -> None:
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(map(str, r.args))}: {r.stderr or r.stdout}")

    def query(self, sql: str, *params) -> list[tuple]:
        import psycopg

        with psycopg.connect(self.url.replace("postgresql+psycopg://", "postgresql://"), autocommit=True) as c:
            return c.execute(sql, params).fetchall()

    def stop(self) -> None:
        subprocess.run(["runuser", "-u", "postgres", "--", str(PG_BIN / "pg_ctl"), "-D", str(self.dir / "data"),
                        "-m", "immediate", "stop"], capture_output=True, timeout=60)
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def net():
    why = unavailable()
    if why is not None:
        pytest.skip(why)
    with Network() as n:
        yield n


def test_a_worker_cut_off_mid_job_its_job_reruns_elsewhere_byte_identical(net, tmp_path):
    if not _worker_exe().exists():
        pytest.fail(f"the C++ worker is not built: {_worker_exe()} (make build)")
    zone = small_harbour(tmp_path)
    local = tmp_path / "local"
    subprocess.run([BAKEFARM, "bake", str(zone), "--tod", "noon", "--out", str(local), "--samples", str(SAMPLES),
                    "--threads", "2", "--products", "irradiance", "--no-progress", "--worker", str(_worker_exe())],
                   check=True, capture_output=True, timeout=300)

    dbhost, sched = net.host("db"), net.host("sched")
    workers = {f"w{i}": net.host(f"w{i}") for i in (1, 2, 3)}
    pg = PostgresOn(dbhost)
    s3 = None
    procs: list[subprocess.Popen] = []
    try:
        # the blob store on the database's host: SeaweedFS's S3 gateway at its address
        s3 = SeaweedS3(tmp_path / "seaweedfs", dbhost.addr, cmd_prefix=dbhost.cmd).start()
        ready = tmp_path / "ready"
        serve_log = tmp_path / "serve.log"
        procs.append(sched.popen(
            [BAKEFARM, "serve", "--host", sched.addr, "--port", "8600", "--data", str(tmp_path / "farm"),
             "--db", pg.url, "--store", s3.store_spec("farm-blobs", "netns"), "--worker-token", WORKER_TOKEN,
             "--submit-token", SUBMIT_TOKEN,
             "--lease-seconds", str(LEASE_S), "--heartbeat-interval", "1", "--log-level", "INFO",
             "--ready-file", str(ready)], stdout=open(serve_log, "ab"), stderr=subprocess.STDOUT,
            env={**os.environ, **CREDENTIALS}))
        wait_until(ready.exists, timeout=120, what=f"the scheduler on {sched.addr}")
        url = f"http://{sched.addr}:8600"
        assert ready.read_text().strip().rstrip("/") == url
        for name, h in workers.items():
            cache = tmp_path / f"cache-{name}"
            cache.mkdir()
            procs.append(h.popen(
                [str(_worker_exe()), "run", "--server", url, "--name", name, "--cache", str(cache), "--threads", "1",
                 "--wait", "2", "--backoff-initial", "0.2", "--backoff-max", "1"],
                env={**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN},
                stdout=open(tmp_path / f"{name}.log", "ab"), stderr=subprocess.STDOUT))
        wait_until(lambda: len(httpx.get(url + "/api/v1/workers").json()) == 3, 60, "three workers")
        ids = {w["worker_id"]: w["name"] for w in httpx.get(url + "/api/v1/workers").json()}
        # the scheduler reaches the database from its own address (the workers never do)
        clients = {r[0] for r in pg.query("SELECT host(client_addr) FROM pg_stat_activity "
                                          "WHERE client_addr IS NOT NULL")}
        assert sched.addr in clients and not clients & {h.addr for h in workers.values()}, clients

        (bake,) = submit_zone(url, zone, "noon", ("irradiance",), samples=SAMPLES)

        def a_level0_lease_baking():
            """A level-0 lease whose worker has its inputs and is baking (a cut before that would
            leave it downloading, with nothing to upload late)."""
            rows = pg.query("SELECT a.lease_id, a.worker_id, j.name, j.id FROM attempts a JOIN jobs j "
                            "ON j.id = a.job_id WHERE a.outcome IS NULL AND j.level = 0 AND j.state = 'leased'")
            for row in rows:
                if any(e.get("lease_id") == row[0] and e.get("msg") in ("scene loaded", "scene reused")
                       for e in json_lines(tmp_path / f"{ids[row[1]]}.log")):
                    return row
            return None

        lease_id, victim_id, job_name, job_id = wait_until(a_level0_lease_baking, 120, "a level-0 job being baked")
        victim = ids[victim_id]
        net.cut(workers[victim])
        cut_at = time.time()

        def redone_elsewhere():
            rows = pg.query("SELECT worker_id, outcome FROM attempts WHERE job_id = %s ORDER BY started_at", job_id)
            return rows if rows[0][1] == "expired" and any(o == "done" for _, o in rows[1:]) else None

        attempts = wait_until(redone_elsewhere, 120, f"{job_name} to expire on {victim} and be baked elsewhere")
        assert attempts[0] == (victim_id, "expired")
        assert all(w != victim_id for w, o in attempts if o == "done")

        # the victim bakes on, cut off, and spools its result: the cable comes back only then, so
        # that what it does with a late result is seen (not only a bake stopped by the 409)
        def victim_baked():
            return any(e.get("msg") == "baked" and e.get("lease_id") == lease_id
                       for e in json_lines(tmp_path / f"{victim}.log"))

        wait_until(victim_baked, 120, f"{victim} to finish its bake while cut off")
        net.mend(workers[victim])

        wait_until(lambda: httpx.get(f"{url}/api/v1/bakes/{bake['bake_id']}").json()["state"] in ("done", "failed"),
                   180, "the bake to end")
        d = httpx.get(f"{url}/api/v1/bakes/{bake['bake_id']}").json()
        assert d["state"] == "done", d["message"]
        assert_same_as_local(Path(d["result_dir"]), local, "irradiance")
        assert {f"netns/{o['sha256'][:2]}/{o['sha256']}" for o in d["outputs"]} <= s3.keys("farm-blobs")

        # back on the network, the victim hears that its lease is gone: its late upload is refused
        # (409: lease_lost) or identical (already_recorded), or its bake is stopped before one
        def victim_heard():
            for e in json_lines(tmp_path / f"{victim}.log"):
                if e.get("lease_id") == lease_id and e.get("msg") in (
                        "uploaded", "upload: lease lost and a different result is recorded; dropped",
                        "upload dropped: the server no longer holds this lease for us; back to leasing",
                        "job stopped"):
                    return e
            return None

        heard = wait_until(victim_heard, 120, f"{victim} to hear of its lost lease after the cable came back")
        assert heard["msg"] != "job stopped", heard  # it had finished: it tried the upload
        if heard["msg"] == "uploaded":
            assert heard["outcome"] == "already_recorded", heard  # identical bytes: 200, nothing recorded again
        if heard["msg"].startswith("upload dropped"):  # the heartbeat's 409 came first; one last try
            assert heard["last_try"] in ("already_recorded", "lease_lost"), heard
        # nothing counted twice: one recorded result per job, the victim's lease stays expired
        per_job = pg.query("SELECT j.name, count(a.lease_id) FILTER (WHERE a.outcome = 'done') FROM jobs j "
                           "LEFT JOIN attempts a ON a.job_id = j.id GROUP BY j.name")
        assert len(per_job) == bake["jobs"] and {n for _, n in per_job} == {1}, per_job
        assert pg.query("SELECT outcome FROM attempts WHERE lease_id = %s", lease_id) == [("expired",)]
        ran = {ids[w] for (w,) in pg.query("SELECT DISTINCT worker_id FROM attempts WHERE outcome = 'done'")}
        print(f"cut {victim} at lease {lease_id[:8]} ({job_name}); it heard: {heard['msg']} "
              f"{heard.get('outcome') or heard.get('last_try') or heard.get('reason') or ''}; "
              f"results from {sorted(ran)}; {time.time() - cut_at:.1f} s from the cut to the end")
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        if s3 is not None:
            s3.stop()
        pg.stop()
