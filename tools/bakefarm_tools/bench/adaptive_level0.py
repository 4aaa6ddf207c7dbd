"""Adaptive stopping on a whole level 0: a bake's level-0 irradiance jobs baked again with other
stopping settings, each texel against a reference of the same jobs at a fixed sample count with
its own seed (the baker's own converged estimate: no model difference, every texel of the level).

Why (docs/results.md, "Adaptive stopping reads low where light is rare"): a texel whose first
samples miss a rare bright path has batches that agree, so its stated error is small exactly when
it reads low; a rule that stops it there is biased. Sub-zones and a few hundred Mitsuba texels
are too few to see a bias of a few tenths of a per cent; a whole level of 262,144 texels is not.

    python -m bakefarm_tools.bench.adaptive_level0 BAKE_DIR [--ref-samples 4096]
        [--variant 'NAME={"min_samples": 256, "check_steps": 2}' ...] [--level K] [--work DIR]

BAKE_DIR is a ``bakefarm bake`` output (its jobs/jobs.jsonl); ``--level`` takes another level's
jobs (its target is then the level's, as planned). A variant is the jobs' ``settings``
with these keys replaced (``null`` removes one; ``"samples"`` sets the job's samples). Without
--variant: the jobs as planned, and the stopping rules this benchmark compared. Per variant:
median and p95 of |A - A_ref| / max(A_ref, 0.05 mean A_ref) of the luminance over free texels
(valid >= 0.999 in both; the reference's noise taken out as in ``bench.fullzone``), the RMS, the
bias (the level's summed luminance against the reference's), stated error / actual error (RMS of
the stated over RMS of the actual, 1 when honest), samples, rays and the worker's seconds (rays
are the repeatable cost: the seconds of two runs of the same work differ by up to 15 % here).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from bakefarm.bake import find_worker
from bakefarm.slices import read_exr

from .fullzone import FLOOR, FREE, lum, texel_errors

REF_SEED = 7777
#: The stopping rules compared in docs/results.md (session 10), as settings over the planned jobs.
DEFAULT_VARIANTS = {
    "first check 64 (final before)": {"min_samples": 64, "check_steps": None},
    "first check 256": {"min_samples": 256, "check_steps": None},
    "first check 256, 2 steps": {"min_samples": 256, "check_steps": 2},
    "first check 512, 2 steps": {"min_samples": 512, "check_steps": 2},
    "first check 256, 2 steps, at most 1024": {"samples": 1024, "min_samples": 256, "check_steps": 2},
    "first check 512, 2 steps, at most 1024": {"samples": 1024, "min_samples": 512, "check_steps": 2},
    "fixed 512": {"samples": 512, "target_rel_error": None, "min_samples": None, "check_steps": None},
    "fixed 1024": {"samples": 1024, "target_rel_error": None, "min_samples": None, "check_steps": None},
}


def level_jobs(bake_dir: Path, level: int = 0) -> list[dict]:
    path = bake_dir / "jobs" / "jobs.jsonl"
    if not path.is_file():
        raise SystemExit(f"{path}: not found (BAKE_DIR must be a `bakefarm bake` output folder)")
    jobs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    out = [j for j in jobs if j["product"] == "irradiance" and j["level"] == level]
    if not out:
        raise SystemExit(f"{path}: no level-{level} irradiance job")
    return out


def with_settings(jobs: list[dict], change: dict, seed: int | None = None) -> list[dict]:
    """The jobs with ``change`` applied to their settings (None removes a key; "samples" is the job's)."""
    out = []
    for j in jobs:
        j = json.loads(json.dumps(j))
        for key, value in change.items():
            if key == "samples":
                j["samples"] = int(value)
            elif value is None:
                j["settings"].pop(key, None)
            else:
                j["settings"][key] = value
        if seed is not None:
            j["seed"] = seed
        out.append(j)
    return out


def folder_for(change: dict) -> str:
    """A variant's folder under --work, named by its settings: a later run with other variants
    never reads another variant's tiles."""
    return "variant-" + hashlib.sha256(json.dumps(change, sort_keys=True).encode()).hexdigest()[:12]


def run_jobs(worker: Path, jobs: list[dict], out: Path, threads: int = 2) -> dict:
    """Bakes ``jobs`` into ``out`` (kept: a folder that has every tile is not baked again)."""
    out.mkdir(parents=True, exist_ok=True)
    log = out / "worker.log"
    if not all((out / f"{j['job_id']}.exr").is_file() for j in jobs) or not log.is_file():
        (out / "jobs.jsonl").write_text("".join(json.dumps(j) + "\n" for j in jobs))
        with log.open("w") as f:
            subprocess.run([str(worker), "bake", "--jobs", str(out / "jobs.jsonl"), "--out-dir", str(out),
                            "--threads", str(threads)], check=True, stdout=f, stderr=subprocess.STDOUT)
    rays = seconds = 0.0
    for line in log.read_text().splitlines():
        if line.startswith("{") and '"event":"done"' in line.replace(" ", ""):
            e = json.loads(line)
            rays += e.get("rays", 0)
            seconds += e.get("seconds", 0)
    return {"rays": rays, "seconds": seconds}


def read_level(folder: Path, jobs: list[dict]) -> dict[str, np.ndarray]:
    """Luminance, its stated error, valid fraction and valid samples of every texel, job by job."""
    parts: dict[str, list[np.ndarray]] = {"lum": [], "se": [], "valid": [], "n": []}
    for j in jobs:
        ch, _, _ = read_exr(folder / f"{j['job_id']}.exr")
        parts["lum"].append(lum(np.stack([ch[c] for c in "RGB"], -1)).ravel())
        parts["se"].append(lum(np.stack([ch[f"se.{c}"] for c in "RGB"], -1)).ravel())
        parts["valid"].append(ch["valid"].ravel())
        parts["n"].append(ch["n"].ravel())
    return {k: np.concatenate(v).astype(np.float64) for k, v in parts.items()}


def compare(bake: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> dict:
    """The figures of the module docstring for one variant against the reference."""
    ok = (bake["valid"] >= FREE) & (ref["valid"] >= FREE)
    if not ok.any():
        raise ValueError("no texel is free in both the bake and the reference")
    r, b = ref["lum"][ok], bake["lum"][ok]
    e = texel_errors(b, r, ref["se"][ok] ** 2)
    scale = np.maximum(r, FLOOR * r.mean())
    stated = float(np.mean((bake["se"][ok] / scale) ** 2))
    return {
        "texels": e["texels"],
        "median": e["median"],
        "p95": e["p95"],
        "rms": e["rms"],
        "bias": float((b - r).sum() / r.sum()),
        "stated_over_actual": math.sqrt(stated) / e["rms"] if e["rms"] > 0 else float("inf"),
        "samples": float(bake["n"][ok].sum()),
        "ref_rel_se": e["ref_se_median"],
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.adaptive_level0", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bake_dir", type=Path)
    p.add_argument("--ref-samples", type=int, default=4096)
    p.add_argument("--variant", action="append", default=[], help="NAME=JSON settings (repeatable)")
    p.add_argument("--work", type=Path, help="folder for the tiles (default BAKE_DIR/adaptive-level0)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--level", type=int, default=0, help="the level whose jobs are baked (default 0)")
    args = p.parse_args(argv)
    variants = dict(DEFAULT_VARIANTS)
    if args.variant:
        variants = {}
        for v in args.variant:
            name, _, text = v.partition("=")
            try:
                variants[name] = json.loads(text)
            except json.JSONDecodeError as e:
                raise SystemExit(f"--variant {name}: not JSON: {e}") from None
    worker = find_worker()
    jobs = level_jobs(args.bake_dir, args.level)
    work = args.work or args.bake_dir / f"adaptive-level{args.level}"
    fixed = {"samples": args.ref_samples, "target_rel_error": None, "min_samples": None, "check_steps": None}
    ref_jobs = with_settings(jobs, fixed, seed=REF_SEED)
    print(f"reference: {len(jobs)} level-{args.level} jobs at {args.ref_samples} samples, seed {REF_SEED}", flush=True)
    ref_dir = work / f"reference-{args.ref_samples}"
    ref_cost = run_jobs(worker, ref_jobs, ref_dir, args.threads)
    ref = read_level(ref_dir, ref_jobs)
    print(f"   {ref_cost['rays'] / 1e6:.0f} M rays, {ref_cost['seconds']:.0f} s", flush=True)
    print("| variant | median | p95 | rms | bias | stated / actual | samples | rays | worker s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, change in variants.items():
        vjobs = with_settings(jobs, change)
        folder = work / folder_for(change)
        cost = run_jobs(worker, vjobs, folder, args.threads)
        c = compare(read_level(folder, vjobs), ref)
        print(f"| {name} | {c['median']:.3%} | {c['p95']:.2%} | {c['rms']:.3%} | {c['bias']:+.3%} | "
              f"{c['stated_over_actual']:.3f} | {c['samples'] / 1e6:.1f} M | {cost['rays'] / 1e6:.0f} M | "
              f"{cost['seconds']:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
