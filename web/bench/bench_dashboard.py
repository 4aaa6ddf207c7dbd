"""Dashboard benchmarks (docs/dashboard.md, "Measured"); not tests.

    .venv/bin/python web/bench/bench_dashboard.py page     # a bake of 10,000 jobs in Chromium
    .venv/bin/python web/bench/bench_dashboard.py sse      # 100 event-stream clients vs dispatch rate
    .venv/bin/python web/bench/bench_dashboard.py history  # the farm's history sampler vs dispatch rate

page: a real ``bakefarm serve`` (SQLite) holding one bake of 10,000 1x1 AO jobs on 5 levels;
the bake page in Debian's Chromium (web/tests/driver.mjs); the script time of its first render
(the page's own performance.now() around the render, and Chromium's ScriptDuration and
TaskDuration for the whole load), five times each with the canvas grid (the page's choice above
1,500 jobs) and, as the baseline of the same run, the list grid (one element a job); after each
first render the page renders again from the same answer 10 times (the minimum: the render's
script time with the machine's load filtered out); then 16 simulated workers
(bakefarm_tools.bench.farm's client) bake for 20 s while the canvas page is open: the script
time of each live update (an event's cell update; the refetch that follows).

sse: the farm benchmark's 16 simulated workers (lease -> heartbeat -> verified result, tiny jobs)
for 20 s against ``bakefarm serve`` with 0, 100, 0, 100, 0 dashboard clients reading the event
stream (one separate process at nice 19 holding 100 connections, reading every byte); the
dispatch rate (cycles/s) of each run.  Clients, workers and server share this machine's cores.
"""

from __future__ import annotations

import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from bakefarm_tools.bench.farm import SUBMIT_TOKEN, _cpu_seconds, _drive, _serve, _stop

WEB = Path(__file__).resolve().parents[1]
#: a valid job document generated from the spec (tests/farm/job_fixtures.py), cut to a 1x1 tile
TEMPLATE = WEB.parent / "baker-worker" / "tests" / "fixtures" / "jobs" / "ao-required.json"
LEVELS = [80, 50, 30, 14, 2]  # tiles a side per level: 6400 + 2500 + 900 + 196 + 4 = 10,000 jobs


def _bake(db_url: str, levels: list[int], per_bake: int | None = None) -> tuple[dict, list[str]]:
    """Bakes of 1x1 AO jobs straight into the database (the farm benchmark's way); their results."""
    from bakefarm.queue.db import make_engine, migrate
    from bakefarm.queue.machine import Farm
    from bakefarm_tools.farm_sim import result_exr

    engine = make_engine(db_url)
    migrate(engine)
    farm = Farm(engine)
    results, jobs = {}, []
    template = json.loads(TEMPLATE.read_text())
    template["zone"]["levels"] = [float(2 ** k) for k in range(max(2, len(levels)))]
    template["zone"]["resolution"] = 1024
    for k, n in enumerate(levels):
        for ty in range(n):
            for tx in range(n):
                job = {**template, "job_id": f"bench-L{k}-T{tx}_{ty}", "level": k, "samples": 1,
                       "tile": {"x": tx, "y": ty, "width": 1, "height": 1}}
                data = result_exr(job)
                results[job["job_id"]] = (data, hashlib.sha256(data).hexdigest())
                jobs.append(job)
    per = per_bake or len(jobs)
    ids = [farm.create_bake(zone="bench", tod=None, product="ao", quality="preview", source="commit",
                            jobs=jobs[i:i + per], key=f"bench-{i}", assemble=False) for i in range(0, len(jobs), per)]
    engine.dispose()
    return results, ids


class Browser:
    def __init__(self, log: Path):
        self.proc = subprocess.Popen(["node", str(WEB / "tests" / "driver.mjs")], cwd=WEB, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=open(log, "ab"), text=True)
        self.lock = threading.Lock()

    def __call__(self, op: str, **kw):
        with self.lock:
            self.proc.stdin.write(json.dumps({"op": op, **kw}) + "\n")
            self.proc.stdin.flush()
            out = json.loads(self.proc.stdout.readline())
        if not out["ok"]:
            raise RuntimeError(out["error"])
        return out["value"]

    def close(self):
        self("close")
        self.proc.wait(timeout=60)


def _q(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p * len(xs)))] if xs else float("nan")


def _first_render(b: Browser, url: str, bake_id: str, grid: str) -> dict:
    """Open the bake page with the ``grid`` kind ("canvas": the page's own choice above 1,500
    jobs; "list": one element a job, the baseline); the script time of its first render."""
    b("goto", url=f"{url}/#/bakes")
    b("evaluate", expr=f"window.__bakefarmGrid = '{grid}', window.__bakefarmPerf = undefined, 1")
    before = b("cdpMetrics")
    t0 = time.perf_counter()
    b("goto", url=f"{url}/#/bakes/{bake_id}")
    b("waitForFunction", expr="window.__bakefarmPerf && window.__bakefarmPerf.first !== null")
    wall = time.perf_counter() - t0
    time.sleep(0.5)  # the layout and paint that follow the render
    after = b("cdpMetrics")
    cells = b("evaluate", expr="document.querySelectorAll('li[data-job]').length + [...document.querySelectorAll("
                               "'canvas.jobgrid')].reduce((a, c) => a + Number(c.dataset.jobs), 0)")
    again = [b("evaluate", expr="window.__bakefarmRenderAgain()") for _ in range(10)]
    return {"grid": grid, "jobs": cells, "first_render_ms": b("evaluate", expr="window.__bakefarmPerf.first"),
            "again_min_ms": min(again), "again_median_ms": statistics.median(again),
            "load_script_ms": 1000 * (after["ScriptDuration"] - before["ScriptDuration"]),
            "load_task_ms": 1000 * (after["TaskDuration"] - before["TaskDuration"]),
            "load_layout_ms": 1000 * (after["LayoutDuration"] - before["LayoutDuration"]),
            "load_wall_s": wall, "load_average": os.getloadavg()[0]}


def bench_page(work: Path, rounds: int = 5) -> dict:
    db = f"sqlite:///{work / 'farm.db'}"
    results, (bake_id,) = _bake(db, LEVELS)
    proc, url = _serve(work, db)
    b = Browser(work / "browser.log")
    try:
        b("goto", url=url + "/")
        b("fill", selector="#token", value=SUBMIT_TOKEN)
        b("click", selector="#token-form button[type=submit]")
        b("waitForFunction", expr="document.getElementById('live').dataset.state === 'on'")
        renders = [_first_render(b, url, bake_id, grid) for _ in range(rounds) for grid in ("list", "canvas")]
        # live: the canvas grid open while 16 simulated workers bake for 20 s
        _first_render(b, url, bake_id, "canvas")
        b("evaluate", expr="window.__bakefarmPerf.event = [], window.__bakefarmPerf.refetch = [], 1")
        drive = {}
        th = threading.Thread(target=lambda: drive.update(_drive(url, results, 20.0, 16)))
        th.start()
        th.join()
        time.sleep(3.0)  # the last refetch
        perf = b("evaluate", expr="window.__bakefarmPerf")
        done = b("evaluate", expr="[...document.querySelectorAll('canvas.jobgrid')].reduce((a, c) => a + "
                                  "Number(c.dataset.done), 0)")
    finally:
        b.close()
        _stop(proc)
    ev, rf = perf["event"], perf["refetch"]

    def med(grid, key):
        return statistics.median(r[key] for r in renders if r["grid"] == grid)

    return {"renders": renders,
            "median_first_render_ms": {g: med(g, "first_render_ms") for g in ("list", "canvas")},
            "min_first_render_ms": {g: min(r["first_render_ms"] for r in renders if r["grid"] == g)
                                    for g in ("list", "canvas")},
            "render_again_min_ms": {g: min(r["again_min_ms"] for r in renders if r["grid"] == g)
                                    for g in ("list", "canvas")},
            "render_again_median_ms": {g: med(g, "again_median_ms") for g in ("list", "canvas")},
            "median_load_script_ms": {g: med(g, "load_script_ms") for g in ("list", "canvas")},
            "median_load_task_ms": {g: med(g, "load_task_ms") for g in ("list", "canvas")},
            "load_average": os.getloadavg()[0], "cycles": drive.get("cycles"), "cells_done": done,
            "events": len(ev), "event_p50_ms": _q(ev, 0.5), "event_p99_ms": _q(ev, 0.99),
            "event_max_ms": max(ev or [0]), "refetches": len(rf), "refetch_p50_ms": _q(rf, 0.5),
            "refetch_max_ms": max(rf or [0])}


SSE_CLIENT = """
import asyncio, sys
host, port, n, token = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
total = [0]
async def one(ready):
    r, w = await asyncio.open_connection(host, port)
    w.write(f"GET /api/v1/events HTTP/1.1\\r\\nHost: {host}\\r\\nAuthorization: Bearer {token}\\r\\n\\r\\n".encode())
    line = await r.readline()
    assert b" 200 " in line, line
    ready.append(1)
    if len(ready) == n:
        print("ready", flush=True)
    while True:
        b = await r.read(65536)
        if not b:
            return
        total[0] += len(b)
async def main():
    ready = []
    await asyncio.gather(*[one(ready) for _ in range(n)])
asyncio.run(main())
"""


def bench_sse(work_root: Path, clients=(0, 100, 0, 100, 0), seconds: float = 20.0, jobs: int = 12000) -> list[dict]:
    out = []
    for i, n in enumerate(clients):
        work = work_root / f"run{i}"
        work.mkdir()
        db = f"sqlite:///{work / 'farm.db'}"
        results, _ = _bake(db, [int(jobs ** 0.5)], per_bake=500)
        proc, url = _serve(work, db)
        cl = None
        try:
            host, port = url.split("//", 1)[1].rsplit(":", 1)
            if n:
                cl = subprocess.Popen(["nice", "-n", "19", sys.executable, "-c", SSE_CLIENT, host, port, str(n),
                                       SUBMIT_TOKEN], stdout=subprocess.PIPE, text=True)
                assert cl.stdout.readline().strip() == "ready"
            c0 = _cpu_seconds(proc.pid)
            r = _drive(url, results, seconds, 16)
            r["server_cpu_ms"] = 1000.0 * (_cpu_seconds(proc.pid) - c0) / max(1, r["cycles"])
            r["clients"] = n
            out.append(r)
        finally:
            if cl is not None:
                cl.kill()
                cl.wait()
            _stop(proc)
    return out


def sample_cost(work: Path, jobs: int = 12000, n: int = 50) -> dict:
    """What one sample of the history costs the scheduler: its query (queued and leased jobs,
    workers online) on a queue of ``jobs`` jobs, median of ``n``; the hub counters cost nothing."""
    from bakefarm.queue.db import make_engine
    from bakefarm.queue.machine import Farm
    from bakefarm_service.history import FarmHistory

    db = f"sqlite:///{work / 'cost.db'}"
    _bake(db, [int(jobs ** 0.5)], per_bake=500)
    engine = make_engine(db)
    try:
        h = FarmHistory(Farm(engine), hub=None)  # type: ignore[arg-type]  (depth() reads no hub)
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            h.depth(time.time())
            ts.append(1000 * (time.perf_counter() - t0))
    finally:
        engine.dispose()
    return {"jobs": jobs, "sample_query_ms_median": statistics.median(ts), "sample_query_ms_max": max(ts),
            "load_average": os.getloadavg()[0]}


def bench_history(work_root: Path, intervals=("0", "0.1", "0", "0.1", "0"), seconds: float = 20.0,
                  jobs: int = 12000) -> list[dict]:
    """The farm's history sampler against dispatch: the same 16 simulated workers with no sampler
    (BAKEFARM_HISTORY_INTERVAL_S=0) and with one sampling every 0.1 s, 100 times its default."""
    out = []
    for i, iv in enumerate(intervals):
        work = work_root / f"hist{i}"
        work.mkdir()
        db = f"sqlite:///{work / 'farm.db'}"
        results, _ = _bake(db, [int(jobs ** 0.5)], per_bake=500)
        os.environ["BAKEFARM_HISTORY_INTERVAL_S"] = iv
        try:
            proc, url = _serve(work, db)
        finally:
            del os.environ["BAKEFARM_HISTORY_INTERVAL_S"]
        try:
            r = _drive(url, results, seconds, 16)
            r["history_interval_s"] = float(iv)
            r["load_average"] = os.getloadavg()[0]
            out.append(r)
        finally:
            _stop(proc)
    return out


def main(argv: list[str]) -> int:
    what = argv[0] if argv else "page"
    with tempfile.TemporaryDirectory(prefix="bakefarm-bench-dash-") as d:
        work = Path(d)
        if what == "page":
            r = bench_page(work)
        elif what == "sse":
            r = bench_sse(work)
            base = statistics.mean(x["cycles_per_s"] for x in r if x["clients"] == 0)
            with_clients = [x["cycles_per_s"] for x in r if x["clients"]]
            r = {"runs": r, "drop_percent": 100.0 * (1 - statistics.mean(with_clients) / base)}
        elif what == "history":
            r = bench_history(work)
            base = statistics.mean(x["cycles_per_s"] for x in r if not x["history_interval_s"])
            sampled = statistics.mean(x["cycles_per_s"] for x in r if x["history_interval_s"])
            r = {"runs": r, "drop_percent": 100.0 * (1 - sampled / base), "one_sample": sample_cost(work)}
        else:
            print(__doc__)
            return 2
    print(json.dumps(r, indent=1))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main(sys.argv[1:]))
