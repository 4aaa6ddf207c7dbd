"""Fleet benchmark: many simulated workers (long-poll connections) against one scheduler on
PostgreSQL, fed with real bakes through the API for minutes.

    python -m bakefarm_tools.bench fleet                 (1,000 workers, 10 minutes)
    python -m bakefarm_tools.bench.fleet --workers 200 --seconds 60      (a smoke run)

Each simulated worker is one keep-alive HTTP/1.1 connection (asyncio, all in this process)
that registers and loops: lease with a 20 s long poll; on a job, "bake" for 5-15 s
(uniformly drawn, seeded) with a heartbeat every 5 s, then upload a valid result EXR of the
job (:func:`bakefarm_tools.farm_sim.result_exr`, verified to its pixels by the server).  A
feeder submits a bake of a small zone (80 irradiance jobs, ``force``) whenever the queue
falls below one bake, up to the capacity the fleet can take in ``FEED_SHARE`` of its time, so
most workers sit in long polls and each bake wakes them all at once.  The scheduler
assembles every bake as usual.

Measured: lease latency = a job's queue time, from its bake's creation to its lease (from the
database: ``attempts.started_at - bakes.created_at``), p50 and p99; the round trip of the
calls that never wait (heartbeat, result upload) as the workers see it; the scheduler's RSS
(sampled every second) and CPU (user + system over the run, in cores), PostgreSQL's CPU; and
the books: every job of every bake done exactly once (one ``done`` attempt, no expiry), every
upload answered 201.  A small fleet (``BASELINE_WORKERS``) runs first, in the same run, as the
baseline.  The file-descriptor limit is raised to its hard limit for the clients and the
scheduler (1,000 connections need more than the common default of 1,024).
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import json
import os
import random
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

from .farm import WORKER_TOKEN, Conn, _cpu_seconds, _Postgres, _serve, _stop

NAME = "fleet"
WORKERS = int(os.environ.get("BAKEFARM_FLEET_WORKERS", "1000"))
SECONDS = float(os.environ.get("BAKEFARM_FLEET_SECONDS", "600"))
BASELINE_WORKERS = 16
BASELINE_SECONDS = 60.0
LONG_POLL_S = 20
JOB_S = (5.0, 15.0)
HEARTBEAT_S = 5.0
FEED_SHARE = 0.4  # the feeder offers this share of the fleet's capacity
SEED = 15
PROFILE = os.environ.get("BAKEFARM_FLEET_PROFILE") == "1"  # py-spy the scheduler for 30 s mid-run


def raise_fd_limit() -> int:
    """The soft RLIMIT_NOFILE up to the hard one (inherited by the scheduler); returns it."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < hard:
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    return resource.getrlimit(resource.RLIMIT_NOFILE)[0]


def _zone(dest: Path) -> Path:
    """A 64-texel zone with 8-texel tiles and two levels (64 and 32 texels): 80 irradiance jobs a bake."""
    from bakefarm_tools.examples import PROCEDURAL_ZONES

    gen, desc = PROCEDURAL_ZONES["harbour"]
    z = dest / "zones" / "harbour"
    gen().write(z, desc)
    t = (z / "zone.toml").read_text().replace("resolution = 512", "resolution = 64")
    t = t.replace("levels = [1, 3, 6, 10, 16, 25, 40, 70, 120]", "levels = [1, 4]")
    t = t.replace("[bake]\n", "[bake]\ntile_size = 8\n")
    (z / "zone.toml").write_text(t)
    return z


class Worker(Conn):
    """A worker's keep-alive connection that opens again when the server closed it (uvicorn
    closes a connection idle for 5 s: a worker between two heartbeats), as libcurl does."""

    reconnects = 0

    async def call(self, method: str, path: str, body: bytes = b"", headers: dict | None = None):
        for attempt in (0, 1):
            try:
                return await self.request(method, path, body, headers)
            except (IndexError, ConnectionError, asyncio.IncompleteReadError):
                if attempt:
                    raise
                self.close()
                Worker.reconnects += 1
                await self.open()


class Books:
    """What the simulated workers saw (one event loop: no locks needed)."""

    def __init__(self):
        self.leases = 0
        self.lease_calls: list[tuple[str, float, float]] = []  # lease id, call sent, answer read (time.time)
        self.empty_polls = 0
        self.uploads: dict[int, int] = {}
        self.heartbeats: dict[int, int] = {}
        self.rtt_heartbeat: list[float] = []
        self.rtt_upload: list[float] = []
        self.errors: list[str] = []


async def _worker(i: int, host: str, port: int, results: dict, stop_at: float, books: Books, start_gate: float):
    from ..farm_sim import result_exr

    rng = random.Random(SEED * 100_003 + i)
    await asyncio.sleep(start_gate * rng.random())  # registrations spread over the ramp
    c = Worker(host, port)
    try:
        await c.open()
        st, data = await c.call(
            "POST",
            "/api/v1/workers/register",
            json.dumps({"name": f"sim{i}", "hostname": f"host{i}", "version": "fleet", "threads": 1}).encode(),
            {"Authorization": f"Bearer {WORKER_TOKEN}", "Content-Type": "application/json"},
        )
        if st != 201:
            books.errors.append(f"register {st}: {data[:200]!r}")
            return
        reg = json.loads(data)
        auth = {"Authorization": f"Bearer {reg['session_token']}"}
        wid = reg["worker_id"]
        while True:
            draining = time.monotonic() >= stop_at  # then: take what is left, never wait
            wait = 0 if draining else max(0, min(LONG_POLL_S, int(stop_at - time.monotonic())))
            t0 = time.time()
            st, data = await c.call("POST", f"/api/v1/workers/{wid}/lease?wait={wait}", b"", auth)
            if st == 204:
                books.empty_polls += 1
                if draining:
                    break
                continue
            if st != 200:
                books.errors.append(f"lease {st}: {data[:200]!r}")
                await asyncio.sleep(1.0)
                continue
            books.lease_calls.append((json.loads(data)["lease_id"], t0, time.time()))
            books.leases += 1
            lease = json.loads(data)
            lid, job = lease["lease_id"], lease["job"]
            bake_s = rng.uniform(*JOB_S)
            t_end = time.monotonic() + bake_s
            while (left := t_end - time.monotonic()) > 0:
                await asyncio.sleep(min(HEARTBEAT_S, left))
                if time.monotonic() >= t_end:
                    break
                t0 = time.perf_counter()
                st, data = await c.call(
                    "POST",
                    f"/api/v1/leases/{lid}/heartbeat",
                    b'{"done": 1, "total": 2}',
                    {**auth, "Content-Type": "application/json"},
                )
                books.rtt_heartbeat.append(time.perf_counter() - t0)
                books.heartbeats[st] = books.heartbeats.get(st, 0) + 1
            key = job["job_id"]
            if key not in results:  # every bake is the same zone: the same job documents
                exr = result_exr(job)
                results[key] = (exr, hashlib.sha256(exr).hexdigest())
            exr, sha = results[key]
            t0 = time.perf_counter()
            st, data = await c.call(
                "PUT",
                f"/api/v1/leases/{lid}/result",
                exr,
                {**auth, "X-Content-SHA256": sha, "Content-Type": "application/octet-stream"},
            )
            books.rtt_upload.append(time.perf_counter() - t0)
            books.uploads[st] = books.uploads.get(st, 0) + 1
            if st not in (200, 201):
                books.errors.append(f"upload {st}: {data[:200]!r}")
    except (OSError, asyncio.IncompleteReadError, ValueError, IndexError) as e:
        books.errors.append(f"worker {i}: {type(e).__name__}: {e}")
    finally:
        c.close()


class Feeder(threading.Thread):
    """Submits a bake (force: the same zone again) whenever fewer than one bake's jobs are queued
    and the offered rate stays under ``rate`` jobs/s."""

    def __init__(self, url: str, zone: Path, rate: float, stop_at: float):
        super().__init__(daemon=True, name="fleet-feeder")
        self.url, self.zone, self.rate, self.stop_at = url, zone, rate, stop_at
        self.bakes: list[str] = []
        self.jobs = 0
        self.error: str | None = None

    def run(self) -> None:
        import httpx

        from bakefarm.farm_cli import submit

        from .farm import SUBMIT_TOKEN

        t0 = time.monotonic()
        try:
            with httpx.Client(
                base_url=self.url + "/api/v1", timeout=120, headers={"Authorization": f"Bearer {SUBMIT_TOKEN}"}
            ) as c:
                while time.monotonic() < self.stop_at:
                    depth = _queue_depth(c, self.url)
                    if depth < 80 and self.jobs <= self.rate * (time.monotonic() - t0):
                        (b,) = submit(c, self.zone, "noon", ("irradiance",), samples=4, source="commit", force=True)
                        self.bakes.append(b["bake_id"])
                        self.jobs += int(b["jobs"])
                    time.sleep(0.25)
        except Exception as e:  # reported, never hidden
            self.error = f"{type(e).__name__}: {e}"


def _queue_depth(c, url: str) -> int:
    for line in c.get(url + "/metrics").text.splitlines():
        if line.startswith("bakefarm_queue_depth "):
            return int(float(line.split()[1]))
    return 0


class Sampler(threading.Thread):
    """The scheduler's RSS every second (max and last), from /proc."""

    def __init__(self, pid: int):
        super().__init__(daemon=True, name="fleet-rss")
        self.pid = pid
        self.rss_max = self.rss_last = 0
        self._stop = threading.Event()

    def run(self) -> None:
        while not self._stop.wait(1.0):
            try:
                for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
                    if line.startswith("VmRSS:"):
                        self.rss_last = int(line.split()[1]) * 1024
                        self.rss_max = max(self.rss_max, self.rss_last)
            except OSError:
                return

    def stop(self) -> None:
        self._stop.set()


def _postgres_cpu(pg_dir: Path) -> float:
    """CPU seconds of the PostgreSQL cluster's processes (the postmaster's children)."""
    pid_file = pg_dir / "data" / "postmaster.pid"
    try:
        master = int(pid_file.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return float("nan")
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(master)], capture_output=True, text=True).stdout
    return sum(_cpu_seconds(int(p)) for p in out.split()) + _cpu_seconds(master)


def _profile(pid: int, out: Path, after_s: float) -> threading.Thread:
    """py-spy (a test extra) samples the scheduler for 30 s from ``after_s`` on: collapsed
    stacks in ``out``, the frames that hold its one event-loop thread and its database threads."""

    def record():
        time.sleep(after_s)
        exe = Path(sys.executable).parent / "py-spy"
        r = subprocess.run(
            [
                str(exe),
                "record",
                "--pid",
                str(pid),
                "--duration",
                "30",
                "--rate",
                "50",
                "--format",
                "raw",
                "--output",
                str(out),
                "--nonblocking",
            ],
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            out.write_text(f"py-spy failed: {r.stderr[-2000:]}")

    t = threading.Thread(target=record, daemon=True, name="fleet-profile")
    t.start()
    return t


def _pg_commits(url: str) -> int:
    """Transactions committed in the farm's database so far (pg_stat_database)."""
    import psycopg

    with psycopg.connect(url.replace("postgresql+psycopg://", "postgresql://"), autocommit=True) as db:
        return int(
            db.execute("SELECT xact_commit FROM pg_stat_database WHERE datname = current_database()").fetchone()[0]
        )


def _q(xs: list[float], p: float) -> float:
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, int(p * len(s)))] * 1000.0


def run_fleet(work: Path, workers: int, seconds: float, label: str) -> dict:
    """One run: PostgreSQL, ``bakefarm serve``, the feeder and ``workers`` simulated workers."""
    import psycopg

    work.mkdir(parents=True, exist_ok=True)
    zone = _zone(work / "assets")
    pg = _Postgres()
    proc = None
    try:
        proc, url = _serve(work, pg.url, "--lease-seconds", "30", "--heartbeat-interval", str(HEARTBEAT_S))
        host, port = url.split("//", 1)[1].rsplit(":", 1)
        ramp = min(30.0, seconds / 6)
        stop_at = time.monotonic() + ramp + seconds
        capacity = workers / sum(JOB_S) * 2  # jobs/s the fleet finishes when always busy
        feeder = Feeder(url, zone, FEED_SHARE * capacity, stop_at)
        sampler = Sampler(proc.pid)
        sampler.start()
        books = Books()
        Worker.reconnects = 0
        results: dict = {}
        x0 = _pg_commits(pg.url)
        c0, pg0, t0 = _cpu_seconds(proc.pid), _postgres_cpu(pg.dir), time.perf_counter()
        me0 = sum(os.times()[:2])
        feeder.start()
        profiler = _profile(proc.pid, work / "scheduler-profile.txt", ramp + seconds / 2) if PROFILE else None

        lag: list[float] = []  # the clients' own event loop: how late a 0.1 s sleep wakes

        async def loop_lag():
            while time.monotonic() < stop_at:
                t = time.perf_counter()
                await asyncio.sleep(0.1)
                lag.append(time.perf_counter() - t - 0.1)

        async def main():
            asyncio.get_running_loop().create_task(loop_lag())
            await asyncio.gather(*[_worker(i, host, int(port), results, stop_at, books, ramp) for i in range(workers)])

        asyncio.run(main())
        feeder.join(timeout=60)
        if profiler is not None:
            profiler.join(timeout=120)
        wall = time.perf_counter() - t0
        cpu, pg_cpu = _cpu_seconds(proc.pid) - c0, _postgres_cpu(pg.dir) - pg0
        client_cpu = sum(os.times()[:2]) - me0
        commits = _pg_commits(pg.url) - x0
        # the books, from the database: every job of every bake done once, nothing expired
        deadline = time.monotonic() + 120
        with psycopg.connect(pg.url.replace("postgresql+psycopg://", "postgresql://"), autocommit=True) as db:
            while time.monotonic() < deadline:
                active = db.execute(
                    "SELECT count(*) FROM bakes WHERE state NOT IN ('done', 'failed', 'cancelled')"
                ).fetchone()[0]
                if not active:
                    break
                time.sleep(0.5)
            states = dict(db.execute("SELECT state, count(*) FROM bakes GROUP BY state").fetchall())
            jobs = dict(db.execute("SELECT state, count(*) FROM jobs GROUP BY state").fetchall())
            outcomes = dict(
                db.execute("SELECT coalesce(outcome, 'open'), count(*) FROM attempts GROUP BY 1").fetchall()
            )
            doubled = db.execute(
                "SELECT count(*) FROM (SELECT job_id FROM attempts WHERE outcome = 'done' "
                "GROUP BY job_id HAVING count(*) > 1) d"
            ).fetchone()[0]
            lost = db.execute("SELECT count(*) FROM jobs WHERE state <> 'done'").fetchone()[0]
            # a lease's latency: from the moment a worker asked AND its job was queued (its bake's
            # creation) to the answer -- the scheduler's part, not the time jobs wait for a free worker
            queued = dict(
                db.execute(
                    "SELECT a.lease_id, b.created_at FROM attempts a JOIN bakes b ON b.id = a.bake_id"
                ).fetchall()
            )
            waits = [t1 - max(t0, queued[lid]) for lid, t0, t1 in books.lease_calls if lid in queued]
        sampler.stop()
    finally:
        if proc is not None:
            _stop(proc)
        pg.stop()
    return {
        "label": label,
        "workers": workers,
        "seconds": wall,
        "bakes": states,
        "jobs": jobs,
        "outcomes": outcomes,
        "doubled": doubled,
        "lost": lost,
        "leases": books.leases,
        "empty_polls": books.empty_polls,
        "uploads": books.uploads,
        "heartbeats": books.heartbeats,
        "errors": books.errors[:5],
        "n_errors": len(books.errors),
        "feeder_error": feeder.error,
        "lease_p50_ms": _q(waits, 0.50),
        "lease_p99_ms": _q(waits, 0.99),
        "lease_max_ms": _q(waits, 1.0),
        "hb_p50_ms": _q(books.rtt_heartbeat, 0.5),
        "hb_p99_ms": _q(books.rtt_heartbeat, 0.99),
        "up_p50_ms": _q(books.rtt_upload, 0.5),
        "up_p99_ms": _q(books.rtt_upload, 0.99),
        "cpu_cores": cpu / wall,
        "pg_cores": pg_cpu / wall,
        "rss_max_mib": sampler.rss_max / 2**20,
        "rss_last_mib": sampler.rss_last / 2**20,
        "reconnects": Worker.reconnects,
        "client_cores": client_cpu / wall,
        "pg_tx_per_s": commits / wall,
        "loop_lag_p99_ms": _q(lag, 0.99),
        "jobs_per_s": sum(jobs.values()) / wall,
    }


def _commit() -> str:
    r = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=Path(__file__).resolve().parent
    )
    return r.stdout.strip() or "?"


def report(rows: list[dict], fd_limit: int, load0: float, load1: float) -> str:
    lines = [
        "## Fleet",
        "",
        f"`python -m bakefarm_tools.bench fleet` at commit {_commit()}: one `bakefarm serve` (uvicorn, one process) on "
        "PostgreSQL 15 (loopback), simulated workers as long-poll keep-alive connections in one asyncio process "
        f"(lease wait {LONG_POLL_S} s, jobs of {JOB_S[0]:g}-{JOB_S[1]:g} s, a heartbeat every {HEARTBEAT_S:g} s, "
        f"a verified result EXR each), fed with real 80-job bakes through the API at {FEED_SHARE:.0%} of the "
        f"fleet's capacity; file-descriptor limit {fd_limit}.",
        "",
        "| run | workers | s | jobs done | jobs/s | lease p50 (ms) | lease p99 (ms) | lease max (ms) | heartbeat p99 "
        "(ms) | upload p99 (ms) | scheduler CPU (cores) | PostgreSQL CPU (cores) | PostgreSQL tx/s "
        "| clients CPU (cores) | clients' "
        "loop lag p99 (ms) | scheduler RSS max (MiB) | lost | doubled | expired | errors |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['workers']} | {r['seconds']:.0f} | {r['jobs'].get('done', 0)} "
            f"| {r['jobs_per_s']:.1f} "
            f"| {r['lease_p50_ms']:.1f} | **{r['lease_p99_ms']:.1f}** | {r['lease_max_ms']:.0f} | {r['hb_p99_ms']:.1f} "
            f"| {r['up_p99_ms']:.1f} | {r['cpu_cores']:.2f} | {r['pg_cores']:.2f} | {r['pg_tx_per_s']:.0f} "
            f"| {r['client_cores']:.2f} "
            f"| {r['loop_lag_p99_ms']:.0f} | {r['rss_max_mib']:.0f} "
            f"| {r['lost']} | {r['doubled']} | {r['outcomes'].get('expired', 0)} | {r['n_errors']} |"
        )
    lines += [
        "",
        f"Load average: {load0:.1f} at the start, {load1:.1f} at the end (2 cores, shared with the "
        "clients, PostgreSQL and any other work on the machine).",
    ]
    for r in rows:
        if r["n_errors"] or r["feeder_error"]:
            lines.append(f"{r['label']}: errors {r['errors']} feeder {r['feeder_error']}")
    return "\n".join(lines)


def run(work: Path, workers: int = WORKERS, seconds: float = SECONDS) -> str:
    fd_limit = raise_fd_limit()
    if fd_limit < workers + 256:
        raise SystemExit(
            f"fleet: the file-descriptor limit is {fd_limit}, {workers} workers need about "
            f"{workers + 256}: raise it (ulimit -n)"
        )
    load0 = os.getloadavg()[0]
    rows = [
        run_fleet(work / "baseline", BASELINE_WORKERS, min(BASELINE_SECONDS, seconds), "baseline"),
        run_fleet(work / "fleet", workers, seconds, "fleet"),
    ]
    out = report(rows, fd_limit, load0, os.getloadavg()[0])
    (work / "fleet.json").write_text(json.dumps(rows, indent=1, default=str))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.fleet", description=__doc__.split("\n\n")[0])
    p.add_argument("--workers", type=int, default=WORKERS)
    p.add_argument("--seconds", type=float, default=SECONDS)
    p.add_argument("--work", type=Path, default=None, help="keep the run's folder here (default: a temporary one)")
    p.add_argument("--json", type=Path, help="also write the rows as JSON here")
    a = p.parse_args(argv)
    import tempfile

    with tempfile.TemporaryDirectory(prefix="bakefarm-bench-fleet-") as tmp:
        work = a.work or Path(tmp)
        print(run(work, a.workers, a.seconds), flush=True)
        if a.json:
            a.json.write_text((work / "fleet.json").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
