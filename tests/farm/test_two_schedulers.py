"""Two schedulers on one PostgreSQL (services/bakefarm_service/leader.py).

Both serve the API (each with its own data folder, as on two hosts; one PostgreSQL and one S3
store, SeaweedFS, between them); exactly one -- the holder of the leader lock -- runs the assembler and the
repository watcher.  ``kill -9`` of that one mid-bake: the other takes the lock within a lease,
its watcher finds the bakes in flight again through their keys, the bake completes and the
source commit is checked in exactly once.  Real ``bakefarm serve`` processes (uvicorn), real
C++ workers (one talking to each scheduler), a bare git remote over ``file://``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scheduler" / "tests"))

import vcskit  # noqa: E402
from farmkit import WORKER_TOKEN, ServeProcess, make_zone, stop_process, wait_until  # noqa: E402
from s3kit import CREDENTIALS, SeaweedS3  # noqa: E402
from vcskit import git  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
LEASE_S = 6.0


def _worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


def _events(log: Path, event: str) -> list[dict]:
    out = []
    if log.exists():
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith("{") and f'"{event}"' in line:
                d = json.loads(line)
                if d.get("event") == event:
                    out.append(d)
    return out


def _db(db_url: str, sql: str, *params) -> list[tuple]:
    import psycopg

    with psycopg.connect(db_url.replace("postgresql+psycopg://", "postgresql://"), autocommit=True) as c:
        return c.execute(sql, params).fetchall()


# --------------------------------------------------------------------------- the lock itself


def test_leader_lock_one_holder_and_takeover_on_postgresql(postgres):
    from bakefarm_service.leader import Leadership, leader_lock

    url = postgres.new_database()
    seen: list[str] = []
    a = Leadership(leader_lock(url), lambda: seen.append("a+"), lambda: seen.append("a-"), poll_s=0.1).start()
    b = Leadership(leader_lock(url), lambda: seen.append("b+"), lambda: seen.append("b-"), poll_s=0.1).start()
    try:
        time.sleep(0.5)  # several polls of the standby
        assert (a.is_leader, b.is_leader) == (True, False) and seen == ["a+"]
        # the leader's session ends (as when its process dies): PostgreSQL drops the lock
        a.lock.conn.close()
        wait_until(lambda: b.is_leader, timeout=10, what="the standby to take the lock")
        wait_until(lambda: not a.is_leader, timeout=10, what="the old leader to step down")
        assert seen[0] == "a+" and sorted(seen[1:]) == ["a-", "b+"]
        # the old leader is a standby now and stays one while b holds the lock
        time.sleep(0.5)
        assert not a.is_leader and b.terms == 1
    finally:
        a.stop()
        b.stop()


def test_leader_lock_on_an_sqlite_file_is_a_flock(tmp_path):
    from bakefarm_service.leader import Leadership, leader_lock

    url = f"sqlite:///{tmp_path / 'farm.db'}"
    a = Leadership(leader_lock(url), lambda: None, lambda: None, poll_s=0.1).start()
    b = Leadership(leader_lock(url), lambda: None, lambda: None, poll_s=0.1).start()
    try:
        assert (a.is_leader, b.is_leader) == (True, False)
        a.stop()
        wait_until(lambda: b.is_leader, timeout=10, what="the standby to take the flock")
    finally:
        a.stop()
        b.stop()


# --------------------------------------------------------------------------- two real schedulers


class TwoSchedulers:
    def __init__(self, tmp: Path, db_url: str, s3: SeaweedS3):
        self.tmp, self.db_url = tmp, db_url
        self.remote = tmp / "remote.git"
        git(tmp, "init", "-q", "--bare", "-b", "main", str(self.remote))
        work = tmp / "work"
        git(tmp, "clone", "-q", str(self.remote), str(work))
        # 32 texels, tiles of 8: 32 irradiance, 32 ao and 16 height jobs
        make_zone(work / "zones", "plaza", resolution=32, tile=8)
        self.human = vcskit.commit_all(work, "plaza")
        self.store = s3.store_spec("farm-" + tmp.name[-20:].lower().replace("_", "-"), "blobs")  # one S3 for both
        env = {"BAKEFARM_VCS_REPO": "file://" + str(self.remote), "BAKEFARM_VCS_BRANCH": "main",
               "BAKEFARM_VCS_POLL_INTERVAL_S": "1", "BAKEFARM_VCS_QUALITY": "preview",
               "BAKEFARM_VCS_SAMPLES": "16", "BAKEFARM_VCS_AUTHOR_NAME": vcskit.FARM_NAME,
               "BAKEFARM_VCS_AUTHOR_EMAIL": vcskit.FARM_EMAIL, **CREDENTIALS}
        self.servers = {}
        for name in ("a", "b"):  # each its own data folder, as on two hosts
            (tmp / name).mkdir()
            self.servers[name] = ServeProcess(tmp / name, db_url, "--store", str(self.store), "--lease-seconds",
                                              str(LEASE_S), "--heartbeat-interval", "1", "--log-level", "INFO",
                                              env=env)
        self.workers: list[subprocess.Popen] = []

    def log(self, name: str) -> Path:
        return self.tmp / name / "serve.log"

    def start_worker(self, name: str, server: str) -> None:
        cache = self.tmp / f"cache-{name}"
        cache.mkdir()
        self.workers.append(subprocess.Popen(
            [str(_worker_exe()), "run", "--server", self.servers[server].url, "--name", name, "--cache", str(cache),
             "--threads", "1", "--wait", "2", "--backoff-initial", "0.2", "--backoff-max", "1"],
            env={**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN},
            stdout=open(self.tmp / f"{name}.log", "ab"), stderr=subprocess.STDOUT))

    def checked_in_or_failed(self) -> list[str]:
        """The farm's check-ins; an AssertionError at once when a bake failed (not a long wait)."""
        failed = _db(self.db_url, "SELECT product, message FROM bakes WHERE state = 'failed'")
        assert not failed, failed
        return self.farm_commits()

    def farm_commits(self) -> list[str]:
        return [c for c in git(self.remote, "rev-list", "main").splitlines()
                if git(self.remote, "log", "-1", "--format=%ae", c) == vcskit.FARM_EMAIL]

    def close(self) -> None:
        for w in self.workers:
            stop_process(w, timeout=10)
        for s in self.servers.values():
            s.stop()


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    with SeaweedS3(tmp_path_factory.mktemp("seaweedfs")) as server:
        yield server


@pytest.fixture
def two(tmp_path, postgres, s3):
    if not _worker_exe().exists():
        pytest.fail(f"the C++ worker is not built: {_worker_exe()} (make build)")
    t = TwoSchedulers(tmp_path, postgres.new_database(), s3)
    yield t
    t.close()


def test_kill_9_of_the_leader_mid_bake_the_other_takes_over_and_checks_in_once(two):
    a, b = two.servers["a"], two.servers["b"]
    a.start(timeout=120)
    wait_until(lambda: _events(two.log("a"), "leader_elected"), timeout=30, what="a to lead")
    b.start(timeout=120)
    # b serves the API but is a standby: it runs no watcher (its webhook route says so) and no assembler
    time.sleep(2 * 1.0 + 0.5)  # two lock polls of b
    assert not _events(two.log("b"), "leader_elected")
    import httpx

    assert httpx.get(b.url + "/api/v1/vcs/status").status_code == 404
    assert httpx.get(a.url + "/api/v1/vcs/status").status_code == 200
    two.start_worker("wa", "a")
    two.start_worker("wb", "b")

    # kill -9 the leader while the watcher's bakes run: some jobs done, others still to do
    def mid_bake():
        done = _db(two.db_url, "SELECT count(*) FROM jobs WHERE state = 'done'")[0][0]
        total = _db(two.db_url, "SELECT count(*) FROM jobs")[0][0]
        return total > 0 and 0 < done < total * 0.6 and (done, total)

    done_at_kill, total = wait_until(mid_bake, timeout=120, what="the bakes to be under way")
    a.proc.send_signal(signal.SIGKILL)
    a.proc.wait(timeout=30)
    killed = time.monotonic()
    assert not two.farm_commits(), "the check-in came before the kill: the test did not kill mid-bake"

    wait_until(lambda: _events(two.log("b"), "leader_elected"), timeout=LEASE_S + 10, what="b to take over")
    took_over = time.monotonic() - killed
    assert took_over < LEASE_S, f"b took the lead {took_over:.1f} s after the kill (lease {LEASE_S} s)"

    wait_until(two.checked_in_or_failed, timeout=300, what="the check-in")
    bakes = _db(two.db_url, "SELECT product, state, message FROM bakes ORDER BY product")
    assert [s for _, s, _ in bakes] == ["done"] * 3, bakes
    # exactly once: one check-in of the human commit, one recorded result per job
    time.sleep(3 * 1.0)  # three more watcher rounds on b: no second check-in
    (commit,) = two.farm_commits()
    trailers = git(two.remote, "log", "-1", "--format=%(trailers:key=Bakefarm-Source-Commit,valueonly)", commit)
    assert trailers.strip() == two.human
    assert git(two.remote, "rev-list", "--count", "main") == "2"
    per_job = _db(two.db_url, "SELECT j.id, count(a.lease_id) FILTER (WHERE a.outcome = 'done') FROM jobs j "
                              "LEFT JOIN attempts a ON a.job_id = j.id GROUP BY j.id")
    assert len(per_job) == total and {n for _, n in per_job} == {1}
    files = git(two.remote, "ls-tree", "-r", "--name-only", commit).splitlines()
    for f in ("baked/plaza/noon/irradiance.exr", "baked/plaza/ao.exr", "baked/plaza/height.exr"):
        assert f in files
    print(f"killed with {done_at_kill}/{total} jobs done; b led {took_over:.1f} s later")


def test_the_standby_serves_workers_while_the_leader_assembles(two):
    """Jobs leased and finished through the standby are assembled by the leader (whose event
    hooks never saw them: its assembler finds them by polling the database)."""
    a, b = two.servers["a"], two.servers["b"]
    a.start(timeout=120)
    b.start(timeout=120)
    two.start_worker("wb", "b")  # every job goes through the standby
    wait_until(two.checked_in_or_failed, timeout=300, what="the check-in")
    assert len(two.farm_commits()) == 1
    assert _events(two.log("a"), "bake_assembled") and not _events(two.log("b"), "bake_assembled")
    assert _events(two.log("a"), "leader_elected") and not _events(two.log("b"), "leader_elected")
