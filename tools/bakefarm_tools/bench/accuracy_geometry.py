"""AO and the height map at final quality: per-texel error against CPU time for candidate sample
counts, on the sub-zones of ``make bench-accuracy`` (bakefarm_tools.bench.accuracy), each against
a converged bake of the same texels (issue 13: each product the settings its own error aim needs).

- AO: the aim is the one issue 13 sets for irradiance, median per-texel error <= 1 % and p95
  <= 5 %, |AO - AO_ref| / max(AO_ref, 0.05 mean_level(AO_ref)) over the texels valid in both
  (AO multiplies the engine's ambient light, so an AO error is a light error of the same size).
  The reference is 16,384 samples a texel with its own seed (4,096 with --quick); its own median
  stated relative error is printed beside the figures. Candidates: plain n samples (8 error
  batches, the job default, or one), and adaptive (a target relative standard error from 64
  samples, at most n, with K error batches: one batch states the pooled sqrt(var / n), which
  overstates a stratified texel's error, so its targets are larger).
- Height: the highest geometry over the texel's stratified down-rays, against the highest over
  16,384 of them (the reference can only be higher: a max over more points). Per texel the
  difference in metres; the report gives the share of texels lower than the reference by more
  than 0.1 m and 1 m, and the p99 difference, over the texels where the reference found geometry
  (a texel that finds nothing where the reference does counts as the whole difference).

CPU time: user + system of the worker run (2 threads), less a 1-sample run's.

    python -m bakefarm_tools.bench.accuracy_geometry [--zones harbour,downtown] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from bakefarm.bake import find_worker
from bakefarm.estimators import FINAL_AO_SETTINGS, FINAL_LEVEL_FACTOR, FINAL_PRODUCT_SAMPLES, level_target
from bakefarm.plan import JOB_SCHEMA
from bakefarm.slices import read_exr
from bakefarm.zones import load_zone

from ..examples import create_examples
from .accuracy import THREADS, cpu_children, subzone

NAME = "accuracy_geometry"
ZONES = ("harbour", "oldtown", "downtown", "delft")
REF_SPP = 16384
REF_SEED = 1000003
AO_FIXED = (64, 128, 256, 512, 1024, 2048)  # 8 error batches (the job default)
AO_FIXED_ONE_BATCH = (1024, 2048)  # error_batches 1: one Sobol sequence a texel, better stratified
#: (level 0's target, most samples, error batches, level factor), from 64 samples; the final
#: default (estimators.FINAL_AO_SETTINGS) is added to them
AO_ADAPTIVE = (
    (0.01, 2048, 8, 1.0),
    (0.01, 2048, 4, 1.0),
    (0.05, 2048, 1, 1.0),
    (0.06, 2048, 1, 1.0),
    (0.07, 2048, 1, FINAL_LEVEL_FACTOR),
)
HEIGHT_FIXED = (4, 16, 64, 256, 2048)
NOTHING = -10000.0


def _jobs(
    zb: dict, product: str, samples: int, seed: int, settings: dict, tag: str, level_factor: float = 1.0
) -> list[dict]:
    """One job a level; with a target, level k's is target x level_factor^k (as the planner's)."""
    levels = [0] if product == "height" else range(len(zb["levels"]))
    out = []
    for k in levels:
        size = zb["resolution"] >> k
        own = dict(settings)
        if own.get("target_rel_error"):
            own["target_rel_error"] = level_target(own["target_rel_error"], level_factor, k)
        out.append(
            {
                "schema": JOB_SCHEMA,
                "job_id": f"{tag}-L{k}",
                "zone": zb,
                "product": product,
                "level": k,
                "tile": {"x": 0, "y": 0, "width": size, "height": size},
                "samples": int(samples),
                "seed": int(seed),
                "settings": {"max_bounces": 64, "include_direct": False, "ao_radius": 10.0, **own},
            }
        )
    return out


def bake(
    worker: Path,
    zb: dict,
    product: str,
    samples: int,
    work: Path,
    tag: str,
    seed: int = 1,
    settings: dict | None = None,
    level_factor: float = 1.0,
) -> dict:
    """One worker run of every level of ``product``: per level Y, valid, n (ao), and the CPU time."""
    work.mkdir(parents=True, exist_ok=True)
    tag = "".join(c if c.isalnum() or c in "-_." else "_" for c in tag)
    jobs = _jobs(zb, product, samples, seed, settings or {}, tag, level_factor)
    jp = work / f"{tag}.jsonl"
    jp.write_text("".join(json.dumps(j) + "\n" for j in jobs))
    start = cpu_children()
    res = subprocess.run(
        [str(worker), "bake", "--jobs", str(jp), "--out-dir", str(work / tag), "--threads", str(THREADS)],
        check=True,
        capture_output=True,
        text=True,
    )
    cpu = cpu_children() - start
    rays = sum(json.loads(line)["rays"] for line in res.stdout.splitlines() if '"event":"done"' in line)
    levels = []
    for j in jobs:
        ch, _, _ = read_exr(work / tag / f"{j['job_id']}.exr")
        levels.append(
            {
                "value": ch["Y"].astype(np.float64),
                "valid": ch["valid"].astype(np.float64),
                "n": ch["n"].astype(np.float64) if "n" in ch else None,
                "se": ch["se.Y"].astype(np.float64) if "se.Y" in ch else None,
            }
        )
    return {"levels": levels, "cpu": cpu, "rays": rays}


def ao_errors(b: dict, ref: dict) -> tuple[np.ndarray, np.ndarray]:
    """Every level's texels valid in both: the relative error against the reference, and the
    absolute one (in units of the unoccluded value, 1)."""
    rel, absolute = [], []
    for lv, rv in zip(b["levels"], ref["levels"], strict=True):
        r = rv["value"]
        free = rv["valid"] >= 0.5
        floor = 0.05 * float(r[free].mean()) if free.any() else 1.0
        ok = free & (lv["valid"] >= 0.5)
        d = np.abs(lv["value"] - r)
        rel.append((d / np.maximum(r, floor))[ok])
        absolute.append(d[ok])
    return np.concatenate(rel), np.concatenate(absolute)


def height_errors(b: dict, ref: dict) -> dict:
    h, r = b["levels"][0]["value"], ref["levels"][0]["value"]
    found = r > NOTHING / 2
    d = np.where(h > NOTHING / 2, r - h, np.inf)[found]  # how much lower than the reference
    return {
        "texels": int(found.sum()),
        "over_0.1m": float((d > 0.1).mean()),
        "over_1m": float((d > 1.0).mean()),
        "p99_m": float(np.percentile(np.minimum(d, 1e4), 99)),
        "missed": int(np.isinf(d).sum()),
        "higher": int((d < -1e-4).sum()),
    }


def _adaptive_name(n: int, settings: dict, factor: float) -> str:
    k = settings["error_batches"]
    return (
        f"ao {settings['target_rel_error']:.2%}{' x 2^(-k/2)' if factor < 1 else ''} from "
        f"{settings['min_samples']}, at most {n}, {k} batch{'es' if k > 1 else ''}"
    )


def run_zone(worker: Path, assets: Path, zone_name: str, work: Path, quick: bool, log=print) -> dict:
    zone = load_zone(assets / zone_name)
    zb = subzone(zone)
    work = work / zone_name
    ref_spp = REF_SPP // 4 if quick else REF_SPP
    overhead = {p: bake(worker, zb, p, 1, work, f"{p}-1")["cpu"] for p in ("ao", "height")}
    out = {"zone": zone_name, "ref_spp": ref_spp, "ao": [], "height": [], "load": list(os.getloadavg())}
    ref = bake(worker, zb, "ao", ref_spp, work, "ao-ref", seed=REF_SEED)
    rel_se = np.concatenate([(lv["se"] / np.maximum(lv["value"], 1e-3))[lv["valid"] >= 0.5] for lv in ref["levels"]])
    out["ao_ref_noise"] = float(np.median(rel_se))
    out["ao_ref_cpu"] = ref["cpu"] - overhead["ao"]
    cands = [(f"ao {n}", n, {}, 1.0) for n in AO_FIXED]
    cands += [(f"ao {n}, 1 batch", n, {"error_batches": 1}, 1.0) for n in AO_FIXED_ONE_BATCH]
    for t, n, k, f in AO_ADAPTIVE:
        settings = {"target_rel_error": t, "min_samples": 64, "error_batches": k}
        cands.append((_adaptive_name(n, settings, f), n, settings, f))
    n = FINAL_PRODUCT_SAMPLES["ao"]
    cands.append(
        (
            _adaptive_name(n, FINAL_AO_SETTINGS, FINAL_LEVEL_FACTOR) + " (final)",
            n,
            FINAL_AO_SETTINGS,
            FINAL_LEVEL_FACTOR,
        )
    )
    for name, n, settings, factor in cands:
        b = bake(worker, zb, "ao", n, work, name, settings=settings, level_factor=factor)
        e, d = ao_errors(b, ref)
        row = {
            "name": name,
            "samples": n,
            "settings": settings,
            "cpu": max(b["cpu"] - overhead["ao"], 1e-3),
            "rays": b["rays"],
            "median": float(np.median(e)),
            "p95": float(np.percentile(e, 95)),
            "abs_median": float(np.median(d)),
            "abs_p95": float(np.percentile(d, 95)),
            "mean_n": float(np.mean(np.concatenate([lv["n"][lv["valid"] >= 0.5] for lv in b["levels"]]))),
        }
        out["ao"].append(row)
        log(
            f"   {name:56s} cpu {row['cpu']:7.2f} s  median {row['median']:.3%}  p95 {row['p95']:.3%}"
            f"  absolute {row['abs_median']:.4f} / {row['abs_p95']:.4f}  mean n {row['mean_n']:.0f}"
        )
    href = bake(worker, zb, "height", ref_spp, work, "height-ref", seed=REF_SEED)
    out["height_ref_cpu"] = href["cpu"] - overhead["height"]
    for n in HEIGHT_FIXED:
        b = bake(worker, zb, "height", n, work, f"height {n}")
        row = {
            "name": f"height {n}",
            "samples": n,
            "cpu": max(b["cpu"] - overhead["height"], 1e-3),
            **height_errors(b, href),
        }
        out["height"].append(row)
        log(
            f"   {row['name']:32s} cpu {row['cpu']:7.2f} s  >0.1 m {row['over_0.1m']:.3%}  >1 m {row['over_1m']:.3%}"
            f"  p99 {row['p99_m']:.2f} m  missed {row['missed']}"
        )
    return out


def report(reports: list[dict]) -> str:
    out = [
        f"### {NAME}: AO and height on the sub-zones (64 m, 1 m texels), reference {reports[0]['ref_spp']:,} samples",
        "",
        "AO, CPU s, median / p95 per-texel relative error (%), and median / p95 absolute error (x 100):",
        "",
        "| candidate | " + " | ".join(r["zone"] for r in reports) + " |",
        "|---|" + "---|" * len(reports),
    ]
    for i, row in enumerate(reports[0]["ao"]):
        cells = [
            f"{r['ao'][i]['cpu']:.2f} s {100 * r['ao'][i]['median']:.2f} / {100 * r['ao'][i]['p95']:.2f}"
            + (
                f"; {100 * r['ao'][i]['abs_median']:.2f} / {100 * r['ao'][i]['abs_p95']:.2f}"
                if "abs_median" in r["ao"][i]
                else ""
            )
            for r in reports
        ]
        out.append(f"| {row['name']} | " + " | ".join(cells) + " |")
    out.append(
        "| reference's own median stated error | "
        + " | ".join(f"{100 * r['ao_ref_noise']:.2f} %" for r in reports)
        + " |"
    )
    out += [
        "",
        "Height, CPU s and the share of texels lower than the reference by > 0.1 m / > 1 m:",
        "",
        "| candidate | " + " | ".join(r["zone"] for r in reports) + " |",
        "|---|" + "---|" * len(reports),
    ]
    for i, row in enumerate(reports[0]["height"]):
        cells = [
            f"{r['height'][i]['cpu']:.2f} s {100 * r['height'][i]['over_0.1m']:.2f} / "
            f"{100 * r['height'][i]['over_1m']:.2f} %"
            for r in reports
        ]
        out.append(f"| {row['name']} | " + " | ".join(cells) + " |")
    loads = [r["load"][0] for r in reports]
    out += ["", f"Load average {min(loads):.1f}-{max(loads):.1f}."]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog=f"python -m bakefarm_tools.bench.{NAME}",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--zones", default=",".join(ZONES), help="comma-separated example zones")
    p.add_argument("--quick", action="store_true", help="a 4,096-sample reference")
    p.add_argument("--out", type=Path, help="write the figures as JSON to this file")
    args = p.parse_args(argv)
    worker = find_worker()
    reports = []
    with tempfile.TemporaryDirectory(prefix="bakefarm-accuracy-geometry-") as tmp:
        work = Path(tmp)
        create_examples(work / "assets")
        for z in args.zones.split(","):
            if z not in ZONES:
                raise SystemExit(f"--zones: unknown zone {z!r} (one of {', '.join(ZONES)})")
            print(f"-- {z} (load average {os.getloadavg()[0]:.2f})", flush=True)
            reports.append(
                run_zone(worker, work / "assets" / "zones", z, work, args.quick, log=lambda s: print(s, flush=True))
            )
            if args.out:
                args.out.write_text(json.dumps(reports, indent=1) + "\n")
    print(report(reports))
    return 0


if __name__ == "__main__":
    sys.exit(main())
