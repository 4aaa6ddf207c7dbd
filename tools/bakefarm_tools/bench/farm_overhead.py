"""Farm overhead on a whole zone: ``bakefarm submit --wait`` on N real workers against
``bakefarm bake --threads N`` of the same zone, in the same run (issue 14, "Farm overhead").

    BAKEFARM_WORKER=$PWD/build/baker-worker/bakefarm-worker \\
        .venv/bin/python -m bakefarm_tools.bench.farm_overhead [--zone harbour] [--resolution 512]
        [--quality final] [--workers 2] [--rounds 1] [--samples N] [--tile-size N]

The zone is an example zone (bakefarm_tools.examples), whole (every level, irradiance + ao +
height at noon) unless ``--resolution`` makes it smaller.  Each round bakes it locally and on the
farm (local first in odd rounds, farm first in even ones, so a load that drifts during the run
falls on both); the farm is a real ``bakefarm serve`` on SQLite and ``bakefarm worker --count N
--nice 0 -- --threads 1`` (the same priority as the local bake: on a shared machine a niced worker
measures the other users, not the farm).  The farm time runs from the start of ``bakefarm submit``
(inputs uploaded, bakes planned) until the scheduler recorded the last bake assembled (polled
every 0.5 s, as ``bakefarm submit --wait`` does, but the poll's delay is not counted: a faster
poll is more requests the scheduler answers on the workers' cores).

Where the farm's time goes comes from its own records (the database's bakes, jobs and attempts,
the workers' JSON logs): the submit's upload and planning, the wait for the first lease, each
worker's baking, its time between a result and its next lease, the tail where one worker has
nothing left while the other still bakes, and the assembly after the last tile.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .farm import SUBMIT_TOKEN, WORKER_TOKEN, _bakefarm, _serve, _stop

NAME = "farm_overhead"
TOD = "noon"


def _zone(work: Path, name: str, resolution: int, tile_size: int | None = None) -> Path:
    from ..examples import LEVELS, PROCEDURAL_ZONES

    gen, desc = PROCEDURAL_ZONES[name]
    z = work / "assets" / "zones" / name
    gen().write(z, desc)
    if resolution != 512:
        t = (z / "zone.toml").read_text()
        n = min(len(LEVELS), resolution.bit_length())  # level k is resolution >> k texels a side
        t = t.replace("resolution = 512", f"resolution = {resolution}")
        t = t.replace(f"levels = {LEVELS}".replace("'", ""), f"levels = {LEVELS[:n]}")
        (z / "zone.toml").write_text(t)
    if tile_size is not None:
        t = (z / "zone.toml").read_text().replace("[bake]\n", f"[bake]\ntile_size = {tile_size}\n")
        (z / "zone.toml").write_text(t)
    return z


def _cpu() -> float:
    """User + system CPU seconds of this process's waited-for children and their descendants."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _local(z: Path, out: Path, how: list[str], threads: int) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of ``bakefarm bake``."""
    c0 = _cpu()
    t0 = time.perf_counter()
    subprocess.run(
        [
            _bakefarm(),
            "bake",
            str(z),
            "--tod",
            TOD,
            "--out",
            str(out),
            *how,
            "--threads",
            str(threads),
            "--no-progress",
        ],
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - t0, _cpu() - c0


def _get(url: str, path: str):
    import httpx

    return httpx.get(url + path, timeout=30).json()


def _farm(work: Path, z: Path, how: list[str], workers: int) -> dict:
    """One farm bake of the zone on a fresh scheduler; its time and its records."""
    work.mkdir(parents=True)
    db = work / "farm.db"
    proc, url = _serve(work, f"sqlite:///{db}", "--heartbeat-interval", "2")
    env = {
        **os.environ,
        "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN,
        "BAKEFARM_SUBMIT_TOKEN": SUBMIT_TOKEN,
        "BAKEFARM_SERVER": url,
    }
    logs = work / "workers.log"
    wk = subprocess.Popen(
        [
            _bakefarm(),
            "worker",
            "--count",
            str(workers),
            "--nice",
            "0",
            "--",
            "--cache",
            str(work / "cache"),
            "--threads",
            "1",
            "--wait",
            "5",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=open(logs, "wb"),
    )
    try:
        deadline = time.monotonic() + 60
        while sum(1 for w in _get(url, "/api/v1/workers") if w.get("online")) < workers:
            if time.monotonic() > deadline or wk.poll() is not None:
                raise RuntimeError(f"the workers did not register: {logs.read_text()[-2000:]}")
            time.sleep(0.1)
        t0 = time.perf_counter()
        wall0 = time.time()
        out = subprocess.run(
            [_bakefarm(), "submit", str(z), "--tod", TOD, *how, "--json"],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        )
        submitted = time.perf_counter() - t0
        ids = [b["bake_id"] for b in json.loads(out.stdout)]
        while True:
            rows = [_get(url, f"/api/v1/bakes/{b}") for b in ids]
            if all(r["state"] in ("done", "failed", "cancelled") for r in rows):
                break
            time.sleep(0.5)  # as `bakefarm submit --wait`; the end is the scheduler's record, not this poll
        polled_s = time.perf_counter() - t0
        if any(r["state"] != "done" for r in rows):
            raise RuntimeError(
                f"a farm bake did not finish: {[(r['product'], r['state'], r['message']) for r in rows]}"
            )
    finally:
        c0 = _cpu()
        _stop(wk)
        workers_cpu = _cpu() - c0  # the workers (and the `bakefarm worker` parent) exit and are waited for here
        _stop(proc)
        server_cpu = _cpu() - c0 - workers_cpu
    return {
        "workers_cpu": workers_cpu,
        "server_cpu": server_cpu,
        "farm_s": polled_s,
        "submit_s": submitted,
        "wall0": wall0,
        "polled_s": polled_s,
        "db": db,
        "logs": logs,
        "results": work / "farm" / "results",
    }


def _breakdown(rec: dict) -> dict:
    """Where the farm's time went, from its database (times are the server's UNIX seconds)."""
    con = sqlite3.connect(rec["db"])
    bakes = con.execute("SELECT id, product, created_at, finished_at, job_count FROM bakes").fetchall()
    att = con.execute(
        "SELECT a.worker_id, a.started_at, a.ended_at, j.name, j.level, j.tile_w, j.tile_h "
        "FROM attempts a JOIN jobs j ON j.id = a.job_id WHERE a.outcome = 'done' "
        "ORDER BY a.started_at"
    ).fetchall()
    con.close()
    t0 = rec["wall0"]
    per: dict[str, list] = {}
    for a in att:
        per.setdefault(a[0], []).append(a)
    gaps, busy, ends = [], {}, {}
    for w, rows in per.items():
        busy[w] = sum(r[2] - r[1] for r in rows)
        ends[w] = rows[-1][2]
        gaps += [b[1] - a[2] for a, b in zip(rows, rows[1:], strict=False)]
    baked = {}
    for line in rec["logs"].read_text(errors="replace").splitlines():
        try:
            ev = json.loads(line)
        except ValueError:
            continue
        if ev.get("msg") == "baked" and "seconds" in ev:
            baked[ev.get("lease_id")] = float(ev["seconds"])
    first_lease = min(a[1] for a in att)
    last_tile = max(a[2] for a in att)
    return {
        "bakes": len(bakes),
        "jobs": sum(b[4] for b in bakes),
        "tile": max(a[5] for a in att),
        "created": min(b[2] for b in bakes) - t0,
        "first_lease": first_lease - t0,
        "last_tile": last_tile - t0,
        "assembled": max(b[3] for b in bakes) - t0,
        "busy": sorted(busy.values()),
        "bake_s": sum(baked.values()),
        "gap_mean_ms": 1000 * sum(gaps) / max(1, len(gaps)),
        "gap_max_ms": 1000 * max(gaps, default=0.0),
        "gaps_s": sum(gaps),
        "tail": max(ends.values()) - min(ends.values()),
        "job_overhead_ms": 1000 * (sum(busy.values()) - sum(baked.values())) / max(1, len(att)),
    }


def _pixels(a: Path, b: Path) -> bool:
    import numpy as np
    import OpenImageIO as oiio

    ia, ib = oiio.ImageInput.open(str(a)), oiio.ImageInput.open(str(b))
    try:
        same = True
        for level in range(64):
            if not (ia.seek_subimage(0, level) and ib.seek_subimage(0, level)):
                return same and not ib.seek_subimage(0, level)
            same = same and np.array_equal(ia.read_image(), ib.read_image())
        return same
    finally:
        ia.close()
        ib.close()


def _identical(local: Path, results: Path) -> dict:
    """Every slice and texture of the farm's bakes against the local bake's: how many files, how
    many byte-identical, and the textures whose pixels (every MIP level) are equal but not bytes."""
    out = {"compared": 0, "equal": 0, "pixels_only": []}
    for p in sorted(results.glob("*/slices/*.exr")) + sorted(results.glob("*/*.exr")):
        q = local / ("slices" if p.parent.name == "slices" else "") / p.name
        out["compared"] += 1
        if q.is_file() and q.read_bytes() == p.read_bytes():
            out["equal"] += 1
        elif q.is_file() and p.parent.name != "slices" and _pixels(p, q):
            out["pixels_only"].append(p.name)
    return out


def measure(
    work: Path,
    *,
    zone: str = "harbour",
    resolution: int = 512,
    quality: str = "final",
    workers: int = 2,
    rounds: int = 1,
    samples: int | None = None,
    tile_size: int | None = None,
) -> list[dict]:
    z = _zone(work, zone, resolution, tile_size)
    how = ["--quality", quality] + (["--samples", str(samples)] if samples else [])
    rows = []
    for i in range(rounds):
        r: dict = {"round": i + 1, "load0": os.getloadavg()[0]}
        local_out = work / f"local-{i}"
        order = ("local", "farm") if i % 2 == 0 else ("farm", "local")
        for what in order:
            if what == "local":
                r["local_s"], r["local_cpu"] = _local(z, local_out, how, workers)
            else:
                rec = _farm(work / f"farm-{i}", z, how, workers)
                r.update(
                    farm_s=rec["farm_s"],
                    submit_s=rec["submit_s"],
                    workers_cpu=rec["workers_cpu"],
                    server_cpu=rec["server_cpu"],
                    **_breakdown(rec),
                )
                r["rec"] = rec
        r.update(_identical(local_out, r.pop("rec")["results"]))
        r["load1"] = os.getloadavg()[0]
        r["farm_s"] = r["assembled"]  # submit's start to the last bake's assembly, as the scheduler recorded it
        r["ratio"] = r["farm_s"] / r["local_s"]
        rows.append(r)
        print(json.dumps(r), file=sys.stderr, flush=True)
    return rows


def report(rows: list[dict], *, zone: str, resolution: int, quality: str, workers: int) -> str:
    lines = [
        f"Farm overhead, {zone} at {resolution} texels, whole zone (irradiance at {TOD} + ao + height), "
        f"{quality} quality, {workers} workers x 1 thread (`--nice 0`) against `bakefarm bake --threads {workers}`:",
        "",
        "| round | load avg (start, end) | local (s) | farm (s) | **ratio** | CPU local / farm workers / "
        "scheduler (s) | tile | jobs | byte-identical |",
        "|---:|---|---:|---:|---:|---|---:|---:|---|",
    ]
    for r in rows:
        same = f"{r['equal']}/{r['compared']} files"
        if r["pixels_only"]:
            same += f"; {', '.join(r['pixels_only'])}: pixels equal, header differs"
        lines.append(
            f"| {r['round']} | {r['load0']:.1f}, {r['load1']:.1f} | {r['local_s']:.1f} | {r['farm_s']:.1f} | "
            f"**{r['ratio']:.3f}** | {r['local_cpu']:.0f} / {r['workers_cpu']:.0f} / {r['server_cpu']:.0f} | "
            f"{r['tile']} | {r['jobs']} | {same} |"
        )
    lines += [
        "",
        "Where the farm's time went (seconds from the start of `bakefarm submit`; per worker: time "
        "holding a lease, of which baking (the workers' own log), and between a result and its next lease):",
        "",
        "| round | bakes created | first lease | last tile | all assembled | leased (s, per worker) | "
        "baked (s, all) | per-job overhead (ms) | gaps mean / max (ms) | tail (s) |",
        "|---:|---:|---:|---:|---:|---|---:|---:|---|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['round']} | {r['created']:.2f} | {r['first_lease']:.2f} | {r['last_tile']:.2f} | "
            f"{r['assembled']:.2f} | {' / '.join(f'{b:.1f}' for b in r['busy'])} | {r['bake_s']:.1f} | "
            f"{r['job_overhead_ms']:.0f} | {r['gap_mean_ms']:.0f} / {r['gap_max_ms']:.0f} | "
            f"{r['tail']:.2f} |"
        )
    lines += [
        "",
        "*Tail*: how long after the first worker's last result the last worker's came (one worker "
        "idle); *per-job overhead*: time holding a lease minus the baking itself (download of the job, "
        "scene cache, EXR write, upload and verification), per job. *CPU*: user + system seconds of "
        "`bakefarm bake` and its worker, of the farm's worker processes, and of `bakefarm serve` (the "
        "machine's load moves these far less than the wall times).",
    ]
    return "\n".join(lines)


def run(work: Path) -> str:
    rows = measure(work)
    return report(rows, zone="harbour", resolution=512, quality="final", workers=2)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bakefarm_tools.bench.farm_overhead",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--zone", default="harbour", choices=("harbour", "oldtown", "downtown"))
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--quality", default="final", choices=("preview", "final"))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--samples", type=int, help="override the quality's samples (bench farm's row: 64)")
    p.add_argument("--tile-size", type=int, help="write [bake] tile_size into zone.toml (bench farm's row: 64)")
    p.add_argument("--keep", type=Path, help="work here and keep it (default: a temporary folder)")
    a = p.parse_args(argv)
    work = a.keep or Path(tempfile.mkdtemp(prefix="bakefarm-bench-overhead-"))
    try:
        rows = measure(
            work,
            zone=a.zone,
            resolution=a.resolution,
            quality=a.quality,
            workers=a.workers,
            rounds=a.rounds,
            samples=a.samples,
            tile_size=a.tile_size,
        )
        if a.samples:
            print(f"(--samples {a.samples}, zone tile_size {a.tile_size or 'as written'})")
        print(report(rows, zone=a.zone, resolution=a.resolution, quality=a.quality, workers=a.workers))
    finally:
        if a.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
