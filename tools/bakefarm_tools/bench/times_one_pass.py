"""All times of day of a zone in one pass (issue 13) against one bake per time of day.

``python -m bakefarm_tools.bench.times_one_pass [--zone harbour] [--resolution 64] [--quality preview final]
[--rounds 2] [--baseline-worker PATH]``

An example zone (written by ``bakefarm examples create``) at a reduced resolution (its levels
that fit), irradiance only: first its times of day as separate jobs (one worker run, one job
per time and tile: what the farm and ``bakefarm bake`` do today), then as joint jobs
(bakefarm.plan.join_times: one pass per tile). Prints the worker's CPU time (user + sys of the
child), wall time, rays traced, and whether every tile has the same bytes both ways; the load
average before and after, since the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

from bakefarm.bake import find_worker, run_worker
from bakefarm.plan import join_times, plan_jobs, write_jobs
from bakefarm.zones import list_times_of_day, load_lighting, load_zone

NAME = "times_one_pass"


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _small_zone(src: Path, dest: Path, resolution: int) -> Path:
    shutil.copytree(src, dest)
    text = (dest / "zone.toml").read_text()
    levels = [float(x) for x in re.search(r"^levels = \[(.*)\]", text, re.M).group(1).split(",")]
    fit = resolution.bit_length()  # a resolution x resolution texture's mip chain
    text = re.sub(r"^resolution = \d+", f"resolution = {resolution}", text, flags=re.M)
    text = re.sub(r"^levels = \[.*\]", f"levels = {levels[:fit]}", text, flags=re.M)
    (dest / "zone.toml").write_text(text)
    return dest


def _run(exe: Path, jobs_run: list[dict], tiles: list[dict], work: Path, threads: int) -> dict:
    path = write_jobs(jobs_run, work / "jobs.jsonl")
    cpu, wall = _child_cpu(), time.perf_counter()
    done = run_worker(exe, path, work / "tiles", tiles, threads)
    cpu, wall = _child_cpu() - cpu, time.perf_counter() - wall
    # a joint job's done lines carry its pass's rays once per time of day
    rays = sum(ev["rays"] / ev.get("times", 1) for ev in done.values())
    return {"cpu": cpu, "wall": wall, "rays": rays, "done": len(done)}


def measure(zone_dir: Path, quality: str, work: Path, threads: int, worker: Path, rounds: int = 2,
            baseline: Path | None = None) -> dict:
    """``rounds`` runs of each way, alternating which goes first (a load that drifts during the run
    weighs on both); CPU and wall times summed over the rounds, rays of one round."""
    zone = load_zone(zone_dir)
    tods = list_times_of_day(zone)
    plans = [plan_jobs(zone, load_lighting(zone, t), "irradiance", quality) for t in tods]
    flat = [j for p in plans for j in p]
    ways = {"alone": flat, "joint": join_times(plans)}
    exes = {"alone": worker, "joint": worker}
    if baseline is not None:  # the same separate jobs with another build (before the one-pass change)
        ways["baseline"], exes["baseline"] = flat, baseline
    total = {w: {"cpu": 0.0, "wall": 0.0, "rays": 0.0} for w in ways}
    for r in range(rounds):
        for w in (list(ways) if r % 2 == 0 else list(ways)[::-1]):
            got = _run(exes[w], ways[w], flat, work / f"{quality}-{w}", threads)
            total[w]["cpu"] += got["cpu"]
            total[w]["wall"] += got["wall"]
            total[w]["rays"] = got["rays"]
    same = all((work / f"{quality}-alone" / "tiles" / f"{j['job_id']}.exr").read_bytes()
               == (work / f"{quality}-joint" / "tiles" / f"{j['job_id']}.exr").read_bytes() for j in flat)
    return {"quality": quality, "tods": tods, "jobs": len(flat), "samples": flat[0]["samples"],
            "alone": total["alone"], "joint": total["joint"], "baseline": total.get("baseline"), "same_bytes": same,
            "rounds": rounds}


def report(zone: str, resolution: int, rows: list[dict], load: tuple) -> str:
    out = [f"### {NAME}: {zone} at {resolution} x {resolution}, irradiance, load {load[0]:.1f} -> {load[1]:.1f}, "
           f"{rows[0]['rounds']} rounds each way (times summed)",
           "",
           "| quality | times of day | jobs | alone CPU s | one pass CPU s | CPU ratio | alone wall s | one pass wall s"
           " | alone rays | one pass rays | ray ratio | same bytes |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a, j = r["alone"], r["joint"]
        out.append(f"| {r['quality']} ({r['samples']}) | {', '.join(r['tods'])} | {r['jobs']} | {a['cpu']:.1f} | "
                   f"{j['cpu']:.1f} | {a['cpu'] / j['cpu']:.2f}x | {a['wall']:.1f} | {j['wall']:.1f} | "
                   f"{a['rays']:,.0f} | {j['rays']:,.0f} | {a['rays'] / j['rays']:.2f}x | {r['same_bytes']} |")
    for r in rows:
        if r["baseline"]:
            b, a = r["baseline"], r["alone"]
            out.append(f"\nbaseline worker, {r['quality']}: separate jobs {b['cpu']:.1f} CPU s, {b['rays']:,.0f} rays "
                       f"(this worker's: {a['cpu']:.1f} s, {a['rays']:,.0f}; CPU ratio {a['cpu'] / b['cpu']:.2f})")
    return "\n".join(out)


def run(work: Path, zone: str = "harbour", resolution: int = 64, qualities=("preview", "final"),
        threads: int = 2, rounds: int = 2, baseline: Path | None = None) -> str:
    from bakefarm_tools.examples import create_examples

    create_examples(work / "examples")
    zone_dir = _small_zone(work / "examples" / "zones" / zone, work / zone, resolution)
    worker = find_worker(None)
    load0 = os.getloadavg()[0]
    rows = [measure(zone_dir, q, work, threads, worker, rounds, baseline) for q in qualities]
    return report(zone, resolution, rows, (load0, os.getloadavg()[0]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.times_one_pass", description=__doc__)
    p.add_argument("--zone", default="harbour")
    p.add_argument("--resolution", type=int, default=64)
    p.add_argument("--quality", nargs="+", default=["preview", "final"])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--baseline-worker", type=Path, help="also bake the separate jobs with this worker (an older build)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bakefarm-times-") as work:
        print(run(Path(work), args.zone, args.resolution, args.quality, args.threads, args.rounds,
                  args.baseline_worker), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
