"""Farm benchmark: simulated lightweight workers drive lease -> heartbeat -> result cycles with
tiny jobs against a real ``bakefarm serve`` (uvicorn) on loopback, on SQLite and PostgreSQL;
then the farm's overhead on a real zone bake (2 real C++ workers vs ``bakefarm bake``).

    python -m bakefarm_tools.bench farm          (make bench-farm)

Cycles/s counts complete cycles (lease + heartbeat + verified result upload) per second of
wall time; lease latency is the client-side time of one lease call (no waiting: the queue is
never empty during the run).  Clients and server share this machine's cores.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..farm_sim import HttpConn

NAME = "farm"
WORKER_TOKEN = "bench-worker-token"
SUBMIT_TOKEN = "bench-submit-token"
CLIENTS = 16
JOBS = 4000
BATCH = 8  # jobs per lease call in the batch rows (issue 14: tiny jobs)
PG_BIN = Path(os.environ.get("BAKEFARM_PG_BIN", "/usr/lib/postgresql/15/bin"))
_JOB_FIXTURES = Path(__file__).resolve().parents[3] / "baker-worker" / "tests" / "fixtures" / "jobs"


# --------------------------------------------------------------------------- the clients (farm_sim.HttpConn)

Conn = HttpConn  # the name bench/fleet.py imports


async def _client(host, port, results: dict, stop_at: float, lat: list, n_done: list, batch: int = 1):
    c = HttpConn(host, port)
    await c.open()
    st, data = await c.request("POST", "/api/v1/workers/register",
                               json.dumps({"name": "bench", "hostname": "localhost", "version": "bench",
                                           "threads": 1}).encode(),
                               {"Authorization": f"Bearer {WORKER_TOKEN}", "Content-Type": "application/json"})
    assert st == 201, data
    reg = json.loads(data)
    auth = {"Authorization": f"Bearer {reg['session_token']}"}
    wid = reg["worker_id"]
    hb = json.dumps({"done": 1, "total": 1}).encode()
    ask = f"/api/v1/workers/{wid}/lease?wait=0" + (f"&max_jobs={batch}" if batch > 1 else "")
    while time.monotonic() < stop_at:
        t0 = time.perf_counter()
        st, data = await c.request("POST", ask, b"", auth)
        lat.append(time.perf_counter() - t0)
        if st == 204:
            break
        assert st == 200, (st, data)
        first = json.loads(data)
        leases = [first, *first.get("more", ())]  # a server without batch leases answers one job
        if len(leases) == 1:
            st, data = await c.request("POST", f"/api/v1/leases/{first['lease_id']}/heartbeat", hb,
                                       {**auth, "Content-Type": "application/json"})
            assert st == 200, (st, data)
        else:  # one heartbeat renews the batch (what a worker baking them one after another sends)
            body = json.dumps({"leases": [{"lease_id": x["lease_id"], "done": 1, "total": 1} for x in leases]})
            st, data = await c.request("POST", "/api/v1/leases/heartbeat", body.encode(),
                                       {**auth, "Content-Type": "application/json"})
            assert st == 200 and all(x["status"] == 200 for x in json.loads(data)["leases"]), (st, data)
        for x in leases:
            exr, sha = results[x["job"]["job_id"]]
            st, data = await c.request("PUT", f"/api/v1/leases/{x['lease_id']}/result", exr,
                                       {**auth, "X-Content-SHA256": sha, "Content-Type": "application/octet-stream"})
            assert st == 201, (st, data)
            n_done[0] += 1
    c.close()


def _drive(url: str, results: dict, seconds: float, clients: int, batch: int = 1) -> dict:
    host, port = url.split("//", 1)[1].rsplit(":", 1)
    lat: list[float] = []
    n_done = [0]

    async def main():
        stop_at = time.monotonic() + seconds
        await asyncio.gather(*[_client(host, int(port), results, stop_at, lat, n_done, batch)
                               for _ in range(clients)])

    t0 = time.perf_counter()
    asyncio.run(main())
    wall = time.perf_counter() - t0
    lat.sort()
    q = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))] * 1000.0  # noqa: E731
    return {"cycles": n_done[0], "seconds": wall, "cycles_per_s": n_done[0] / wall,
            "lease_p50_ms": q(0.50), "lease_p99_ms": q(0.99), "batch": batch}


# --------------------------------------------------------------------------- fixtures


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Postgres:
    def __init__(self):
        self.dir = Path(tempfile.mkdtemp(prefix="bakefarm-bench-pg-"))
        self.port = _free_port()
        self.pre = []
        if os.geteuid() == 0:
            shutil.chown(self.dir, "postgres", "postgres")
            self.pre = ["runuser", "-u", "postgres", "--"]
        data = self.dir / "data"
        self._run([str(PG_BIN / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust", "--no-sync",
                   "--no-instructions"])
        # durable defaults (fsync on): the numbers are what a real farm would see
        self._run([str(PG_BIN / "pg_ctl"), "-D", str(data), "-o",
                   f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1", "-l", str(self.dir / "log"),
                   "-w", "start"])
        self.url = f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/postgres"

    def _run(self, cmd):
        subprocess.run(self.pre + cmd, check=True, capture_output=True, timeout=120)

    def stop(self):
        try:
            self._run([str(PG_BIN / "pg_ctl"), "-D", str(self.dir / "data"), "-m", "fast", "stop"])
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


def _bakefarm() -> str:
    return str(Path(sys.executable).parent / "bakefarm")


def _serve(work: Path, db_url: str, *extra: str, pythonpath: str | None = None) -> tuple[subprocess.Popen, str]:
    """``bakefarm serve`` on ``db_url``; ``pythonpath``: the server runs that tree's code (a
    baseline measured in the same run)."""
    ready = work / f"ready-{time.monotonic_ns()}"
    env = {**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN, "BAKEFARM_SUBMIT_TOKEN": SUBMIT_TOKEN}
    if pythonpath is not None:
        env["PYTHONPATH"] = pythonpath
    proc = subprocess.Popen([_bakefarm(), "serve", "--port", "0", "--data", str(work / "farm"), "--db", db_url,
                             "--log-level", "WARNING", "--ready-file", str(ready), *extra],
                            env=env, stdout=subprocess.DEVNULL, stderr=open(work / "serve.log", "ab"))
    deadline = time.monotonic() + 60
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"bakefarm serve did not start: {(work / 'serve.log').read_text()[-2000:]}")
        time.sleep(0.05)
    return proc, ready.read_text().strip()


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _queue_jobs(db_url: str, n: int, tag: str = "") -> dict:
    """Synthetic bakes of 1x1 height jobs straight into the database; their result EXRs.
    ``tag``: another run's bakes in the same database (bakes of the same key are one bake)."""
    from bakefarm.queue.db import make_engine, migrate
    from bakefarm.queue.machine import Farm

    from ..farm_sim import result_exr

    engine = make_engine(db_url)
    migrate(engine)
    farm = Farm(engine)
    results = {}
    per = 500
    # a job document the protocol's schema accepts (the spec's own fixture), made a 1x1 tile
    template = json.loads((_JOB_FIXTURES / "height-required.json").read_text())
    for b in range((n + per - 1) // per):
        jobs = []
        for i in range(b * per, min(n, (b + 1) * per)):
            job = {**template, "job_id": f"bench-{i}", "samples": 1,
                   "tile": {"x": 0, "y": 0, "width": 1, "height": 1}}
            data = result_exr(job)
            results[job["job_id"]] = (data, hashlib.sha256(data).hexdigest())
            jobs.append(job)
        farm.create_bake(zone="bench", tod=None, product="height", quality="preview",
                         source="artist" if b % 2 else "commit", jobs=jobs, key=f"bench-{tag}{b}", assemble=False)
    engine.dispose()
    return results


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc)."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    except OSError:
        return float("nan")


def bench_empty(n: int = 8000, clients: int = CLIENTS) -> float:
    """Server CPU (ms) of one request to an empty FastAPI route under the same uvicorn."""
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "bakefarm_tools.bench.empty_app:app", "--port",
                             str(port), "--log-level", "warning", "--no-access-log"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("the empty FastAPI app did not start") from None
                time.sleep(0.05)

        async def one():
            c = HttpConn("127.0.0.1", port)
            await c.open()
            for _ in range(n // clients):
                st, _ = await c.request("POST", "/empty", b"", {"Authorization": "Bearer x" * 4})
                assert st == 200, st
            c.close()

        async def main():
            await asyncio.gather(*[one() for _ in range(clients)])

        c0 = _cpu_seconds(proc.pid)
        asyncio.run(main())
        return 1000.0 * (_cpu_seconds(proc.pid) - c0) / (n // clients * clients)
    finally:
        _stop(proc)


def bench_cycles(work: Path, db_url: str, label: str, n: int = JOBS, clients: int = CLIENTS, batch: int = 1,
                 pythonpath: str | None = None) -> dict:
    """Cycles of ``clients`` workers on ``n`` queued jobs, ``batch`` jobs per lease call."""
    results = _queue_jobs(db_url, n, tag=f"{label}-{batch}-{time.monotonic_ns()}-")
    proc, url = _serve(work, db_url, pythonpath=pythonpath)
    try:
        c0 = _cpu_seconds(proc.pid)
        r = _drive(url, results, 60.0, clients, batch)
        r["server_cpu_ms"] = 1000.0 * (_cpu_seconds(proc.pid) - c0) / max(1, r["cycles"])
    finally:
        _stop(proc)
    r["backend"] = label
    return r


# --------------------------------------------------------------------------- overhead on a real zone


def bench_overhead(work: Path) -> dict | None:
    """Wall time of a zone bake through the farm (2 real workers, 1 thread each) over
    ``bakefarm bake --threads 2`` of the same zone."""
    from bakefarm.bake import find_worker

    try:
        exe = find_worker()
    except Exception:
        return None
    if subprocess.run([str(exe), "run", "--help"], capture_output=True).returncode != 0:
        return None
    from ..examples import PROCEDURAL_ZONES

    gen, desc = PROCEDURAL_ZONES["harbour"]
    z = work / "assets" / "zones" / "harbour"
    gen().write(z, desc)
    t = (z / "zone.toml").read_text().replace("resolution = 512", "resolution = 128")
    t = t.replace("levels = [1, 3, 6, 10, 16, 25, 40, 70, 120]", "levels = [1, 3, 6, 10, 16, 25, 40, 70]")
    t = t.replace("[bake]\n", "[bake]\ntile_size = 64\n")
    (z / "zone.toml").write_text(t)
    samples = "64"
    t0 = time.perf_counter()
    subprocess.run([_bakefarm(), "bake", str(z), "--tod", "noon", "--out", str(work / "local"), "--samples", samples,
                    "--threads", "2", "--no-progress"], check=True, capture_output=True)
    local = time.perf_counter() - t0
    db = f"sqlite:///{work / 'overhead.db'}"
    proc, url = _serve(work, db, "--heartbeat-interval", "2")
    env = {**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN, "BAKEFARM_SUBMIT_TOKEN": SUBMIT_TOKEN,
           "BAKEFARM_SERVER": url}
    workers = subprocess.Popen([_bakefarm(), "worker", "--count", "2", "--", "--cache", str(work / "cache"),
                                "--threads", "1", "--wait", "5"], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)  # let both register (not counted)
        t0 = time.perf_counter()
        subprocess.run([_bakefarm(), "submit", str(z), "--tod", "noon", "--samples", samples, "--wait"],
                       env=env, check=True, capture_output=True)
        farm = time.perf_counter() - t0
    finally:
        _stop(workers)
        _stop(proc)
    same = all((work / "local" / "slices" / p.name).read_bytes() == p.read_bytes()
               for p in (work / "farm" / "results").glob("*/slices/*.exr"))
    return {"local_s": local, "farm_s": farm, "ratio": farm / local, "identical": same}


def run(work: Path) -> str:
    load0 = os.getloadavg()[0]
    empty = [bench_empty()]
    (work / "sqlite").mkdir(parents=True, exist_ok=True)
    sqlite = f"sqlite:///{work / 'sqlite' / 'bench.db'}"
    rows = [bench_cycles(work / "sqlite", sqlite, "SQLite (WAL, one file)", batch=b) for b in (1, BATCH)]
    empty.append(bench_empty())
    pg_note = ""
    if (PG_BIN / "initdb").exists():
        pg = _Postgres()
        try:
            (work / "pg").mkdir()
            rows += [bench_cycles(work / "pg", pg.url, "PostgreSQL 15 (loopback)", batch=b) for b in (1, BATCH)]
        finally:
            pg.stop()
        empty.append(bench_empty())
    else:
        pg_note = "\n(PostgreSQL not installed: skipped.)\n"
    load1 = os.getloadavg()[0]
    ov = bench_overhead(work)
    load2 = os.getloadavg()[0]
    lines = [
        "## Farm",
        "",
        "`make bench-farm` (`python -m bakefarm_tools.bench farm`): a real `bakefarm serve` (uvicorn, one process) on",
        f"loopback; {CLIENTS} simulated workers (asyncio keep-alive HTTP clients in one process, sharing the",
        "machine's 2 cores with the server) each loop lease -> heartbeat -> result upload on "
        f"{JOBS} tiny jobs",
        "(1x1 height tiles; every upload is hashed, its EXR header verified and stored in the blob store).",
        "",
        f"A row of {BATCH} jobs per lease asks `leaseJob` for up to {BATCH} jobs (`max_jobs`), renews them with one",
        "`heartbeatLeases` and uploads each result on its own; a cycle is still one job (its lease, heartbeat",
        "and verified upload), and the lease latency is that of one lease call.",
        "",
        "| database | jobs per lease | cycles | seconds | cycles/s | lease p50 (ms) | lease p99 (ms) |"
        " server CPU per cycle (ms) | in empty requests | cycles/s per free core |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    empty_ms = sorted(empty)[len(empty) // 2]
    for r in rows:
        cap = 1000.0 / r["server_cpu_ms"] if r["server_cpu_ms"] > 0 else float("nan")
        lines.append(f"| {r['backend']} | {r['batch']} | {r['cycles']} | {r['seconds']:.2f} | "
                     f"**{r['cycles_per_s']:.0f}** | "
                     f"{r['lease_p50_ms']:.1f} | {r['lease_p99_ms']:.1f} | {r['server_cpu_ms']:.2f} | "
                     f"{r['server_cpu_ms'] / empty_ms:.1f} | {cap:.0f} |")
    lines += ["", "The scheduler is one process (its Python code runs on one core); *cycles/s per free core* is "
              "1000 / its CPU milliseconds per cycle: the rate when nothing else competes for that core "
              "(PostgreSQL's own processes not counted).",
              "",
              "*In empty requests*: the server CPU of a cycle over that of one request to an empty FastAPI route "
              "(`bakefarm_tools.bench.empty_app`, same uvicorn, same clients) measured in this run, "
              f"{' / '.join(f'{e:.3f}' for e in empty)} ms (before, between and after the databases; the median "
              "is used): the machine's load changes this ratio far less than the milliseconds."]
    lines.append(pg_note)
    lines.append(f"Load average on the machine when the run started: {load0:.1f}, when the dispatch runs ended: "
                 f"{load1:.1f} (2 cores; other work running at the same time lowers these figures).")
    lines.append("")
    if ov is not None:
        lines += [
            "Farm overhead on a real zone (harbour at 128 texels, 8 levels, 64-texel tiles, 64 samples, "
            "irradiance + ao + height):",
            "",
            "| `bakefarm bake --threads 2` (s) | farm, 2 workers x 1 thread, SQLite (s) | ratio | byte-identical |",
            "|---:|---:|---:|---|",
            f"| {ov['local_s']:.2f} | {ov['farm_s']:.2f} | {ov['ratio']:.2f} | {'yes' if ov['identical'] else 'NO'} |",
            "",
            "The farm time runs from `bakefarm submit` (input upload included) until every bake is assembled; "
            f"load average {load1:.1f} before, {load2:.1f} after.",
        ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- before and after in one run


def ab(base: Path, *, rounds: int = 2, jobs: int = JOBS, batch: int = BATCH, backends=("sqlite", "pg")) -> list[dict]:
    """The dispatch cycle of the tree ``base`` (``git archive <sha> scheduler services tools``
    unpacked there) and of this tree, alternated in one run: each round runs base with single
    leases, this tree with single leases, this tree with batches; the load average at each
    start.  Prints one JSON line per run."""
    here = Path(__file__).resolve().parents[3]
    path = lambda t: f"{t}/scheduler:{t}/services:{t}/tools"  # noqa: E731
    work = Path(tempfile.mkdtemp(prefix="bakefarm-bench-ab-"))
    out = []
    print(json.dumps({"empty_request_ms": bench_empty(), "load": os.getloadavg()[0]}), flush=True)
    for be in backends:
        pg = _Postgres() if be == "pg" else None
        try:
            for r in range(rounds):
                for tree, b in (("base", 1), ("now", 1), ("now", batch)):
                    d = work / f"{be}-{tree}-{b}-{r}"
                    d.mkdir()
                    db = pg.url if pg else f"sqlite:///{d / 'bench.db'}"
                    load = os.getloadavg()[0]
                    res = bench_cycles(d, db, be, n=jobs, batch=b, pythonpath=path(base if tree == "base" else here))
                    res.update(tree=tree, load=load, round=r)
                    out.append(res)
                    print(json.dumps(res), flush=True)
        finally:
            if pg:
                pg.stop()
    print(json.dumps({"empty_request_ms": bench_empty(), "load": os.getloadavg()[0]}), flush=True)
    shutil.rmtree(work, ignore_errors=True)
    return out


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.farm",
                                description="ab: the dispatch cycle before (BASE tree) and now, alternated")
    p.add_argument("mode", choices=["ab"])
    p.add_argument("--base", type=Path, required=True, help="an unpacked `git archive <sha> scheduler services tools`")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--jobs", type=int, default=JOBS)
    p.add_argument("--batch", type=int, default=BATCH)
    p.add_argument("--backends", default="sqlite,pg")
    a = p.parse_args()
    ab(a.base, rounds=a.rounds, jobs=a.jobs, batch=a.batch, backends=tuple(a.backends.split(",")))
