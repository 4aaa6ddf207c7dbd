"""Final quality from the chart (issue 13 item 5): per-texel error against CPU time for the candidate
``final`` settings, on the sub-zones of ``make bench-accuracy`` (bakefarm_tools.bench.accuracy).

The issue's aim for ``final``: median per-texel error <= 1 % and p95 <= 5 % against a converged
reference. Each candidate (a most-samples count, an adaptive target per level, a first check, next-
event estimation of emitters on or off, a validity rule) bakes all levels of the sub-zone in one
worker run; the report gives, per candidate:

- the per-texel relative error of the luminance, |A - A_ref| / max(A_ref, 0.05 mean_level(A_ref)),
  over the texels valid in both, median and p95 of all texels (level 0 is 3/4 of them) and per level;
- the runtime lookup error: the lookup a game makes (bilinear in a slice, linear between the two
  slices around the height; invalid texels filled as in a bake) at random free-space points, 1/2
  anywhere in the volume and 1/2 near the ground (1-6 m), against the same lookup in the reference;
  and each level's share of it (that level alone from the candidate, the others from the reference);
- CPU time (user + system, 2 threads, less a 1-sample run's) and rays.

The reference is the plain path tracer at 16,384 samples a texel (4,096 with --quick) with its own
seed; its own median stated relative error is printed beside the figures (it adds in quadrature).

    python -m bakefarm_tools.bench.accuracy_final [--zones harbour:noon,delft] [--quick] [--out docs/results]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bakefarm.bake import find_worker, repo_root
from bakefarm.estimators import level_target, quality_settings
from bakefarm.zones import load_lighting, load_zone

from ..examples import create_examples
from .accuracy import LUMA, OVERHEAD, SUB_SIZE, ZONES, Bake, _filled_lum, _layered, bake_subzone, subzone

REF_SPP = 16384
REF_SEED = 1000003
LOOKUPS = 4000


@dataclass(frozen=True)
class Candidate:
    name: str
    samples: int                 # the most samples a texel takes (the zone's [quality.final] samples)
    settings: dict = field(default_factory=dict)
    level_factor: float | None = None  # adaptive target of level k = settings' target * level_factor ** k

    def level_settings(self, k: int) -> dict:
        t = self.settings.get("target_rel_error")
        if not t or self.level_factor is None:
            return {}
        return {"target_rel_error": level_target(t, self.level_factor, k)}


def candidates(lighting: dict) -> list[Candidate]:
    """The settings the chart compares; "shipped" is bakefarm.estimators' final at its samples."""
    from bakefarm.estimators import FINAL_LEVEL_FACTOR, FINAL_SAMPLES

    shipped = quality_settings("final", lighting)
    out = [Candidate(f"path {n}", n) for n in (256, 512, 1024, 2048)]
    for cap in (1024, 2048):
        for t in (0.02, 0.015, 0.0125, 0.01):
            out.append(Candidate(f"{t:.2%} from 64, cap {cap}", cap, {"target_rel_error": t, "min_samples": 64}))
    base = {"target_rel_error": 0.0125}
    down = 2 ** -0.5
    out += [
        Candidate("1.00% from 64, cap 256 (final before issue 13 item 5)", 256,
                  {"target_rel_error": 0.01, "min_samples": 64}),
        Candidate("1.50% x 2^(-k/2) from 64, cap 2048", 2048, {"target_rel_error": 0.015, "min_samples": 64}, down),
        Candidate("1.50% x 2^(-k/2) from 64, cap 4096", 4096, {"target_rel_error": 0.015, "min_samples": 64}, down),
        Candidate("1.25% x 2^(-k/2) from 64, cap 4096", 4096, {**base, "min_samples": 64}, down),
        Candidate("1.00% x 2^(-k/2) from 64, cap 2048", 2048, {"target_rel_error": 0.01, "min_samples": 64}, down),
        # the first check later, checks half-way between the doublings (session 10: early stops read low)
        Candidate("1.00% x 2^(-k/2) from 256, 2 steps, cap 2048", 2048,
                  {"target_rel_error": 0.01, "min_samples": 256, "check_steps": 2}, down),
        Candidate("1.00% x 2^(-k/2) from 512, 2 steps, cap 2048", 2048,
                  {"target_rel_error": 0.01, "min_samples": 512, "check_steps": 2}, down),
        Candidate("1.00% x 2^(-k/2) from 256, 2 steps, cap 1024", 1024,
                  {"target_rel_error": 0.01, "min_samples": 256, "check_steps": 2}, down),
        Candidate("1.25% from 32, cap 2048", 2048, {**base, "min_samples": 32}),
        Candidate("1.25% from 128, cap 2048", 2048, {**base, "min_samples": 128}),
        # finer targets up the chain: each level's share of the lookup error alike at least cost when
        # lookups spread over the levels and each level has 1/4 of the texels of the one below
        Candidate("1.25% x 2^(-k/2) from 64, cap 2048", 2048, {**base, "min_samples": 64}, down),
        # coarser targets up the chain (upper levels have few texels: the per-texel median hardly sees them)
        Candidate("1.25% x 2^(k/2) from 64, cap 2048", 2048, {**base, "min_samples": 64}, 2 ** 0.5),
        Candidate("1.25% from 64, cap 2048, no emitter NEE", 2048,
                  {**base, "min_samples": 64, "sample_emitters": False}),
        # the w_only rule is measured against a paired reference: its error is the rules' difference too
        Candidate("1.25% from 64, cap 2048, w_only", 2048, {**base, "min_samples": 64, "validity": "w_only"}),
    ]
    out.append(Candidate("shipped final", FINAL_SAMPLES, shipped, FINAL_LEVEL_FACTOR))
    return out


def _lum(x):
    return np.asarray(x) @ LUMA


def texel_errors(bake: Bake, ref: Bake) -> list[np.ndarray]:
    """Per level: the relative luminance error of every texel valid in both."""
    out = []
    for lv, rv in zip(bake.levels, ref.levels, strict=True):
        r = _lum(rv["value"])
        ok = (rv["valid"] >= 0.5) & (lv["valid"] >= 0.5)
        free = rv["valid"] >= 0.5  # the floor is the reference's alone: the same for every candidate
        floor = 0.05 * float(r[free].mean()) if free.any() else 1.0
        out.append((np.abs(_lum(lv["value"]) - r) / np.maximum(r, floor))[ok])
    return out


def ref_noise(ref: Bake) -> float:
    """The reference's median stated relative error (luminance; channel errors summed, an upper bound)."""
    vals = []
    for rv in ref.levels:
        r = _lum(rv["value"])
        ok = (rv["valid"] >= 0.5) & (r > 0)
        vals.append(_lum(rv["se"])[ok] / r[ok])
    return float(np.median(np.concatenate(vals)))


class Lookups:
    """Random free-space points and the reference's lookups at them."""

    def __init__(self, zb: dict, ref: Bake, n: int):
        b, self.heights = zb["bounds"], zb["levels"]
        rng = np.random.default_rng(17)
        ys = np.concatenate([rng.uniform(self.heights[0], self.heights[-1], n // 2),
                             rng.uniform(self.heights[0], 6.0, n - n // 2)])
        self.pts = np.column_stack([rng.uniform(b["x0"], b["x1"], n), ys, rng.uniform(b["z0"], b["z1"], n)])
        self.x0, self.z0 = b["x0"], b["z0"]
        self.ref_layers = _filled_lum(ref)
        self.truth = self.lookup(self.ref_layers)
        self.floor = 0.05 * float(self.truth.mean())

    def lookup(self, layers) -> np.ndarray:
        return _layered(layers, self.heights, self.x0, self.z0, SUB_SIZE, self.pts)

    def errors(self, layers) -> np.ndarray:
        return np.abs(self.lookup(layers) - self.truth) / np.maximum(self.truth, self.floor)

    def level_rms(self, layers) -> list[float]:
        """Each level's share of the lookup error: the RMS error with only that level from ``layers``."""
        out = []
        for k in range(len(layers)):
            mixed = [layers[j] if j == k else self.ref_layers[j] for j in range(len(layers))]
            out.append(float(np.sqrt(np.mean(self.errors(mixed) ** 2))))
        return out


def run_zone(worker, assets: Path, zone_name: str, tod: str, work: Path, quick: bool, only=None) -> dict:
    """``only``: candidate names to run (all if None)."""
    zone = load_zone(assets / zone_name)
    lighting = load_lighting(zone, tod).to_job()
    zb = subzone(zone)
    work = work / f"final-{zone_name}-{tod}"
    t0 = time.perf_counter()
    OVERHEAD["seconds"] = 0.0
    OVERHEAD["seconds"] = bake_subzone(worker, zb, lighting, 1, {}, work, "overhead", repeats=3).seconds
    ref_spp = REF_SPP // 4 if quick else REF_SPP
    ref = bake_subzone(worker, zb, lighting, ref_spp, {}, work, "ref", seed=REF_SEED)
    looks = Lookups(zb, ref, LOOKUPS)
    rows = []
    for c in candidates(lighting):
        if only is not None and c.name not in only:
            continue
        b = bake_subzone(worker, zb, lighting, c.samples, c.settings, work, c.name, level_settings=c.level_settings)
        per = texel_errors(b, ref)
        allerr = np.concatenate(per)
        layers = _filled_lum(b)
        le = looks.errors(layers)
        texels = sum(int((lv["valid"] >= 0.5).sum()) for lv in b.levels)
        rows.append({
            "name": c.name, "samples": c.samples, "settings": c.settings, "level_factor": c.level_factor,
            "cpu": b.seconds, "rays": b.rays, "rays_per_texel": b.rays / max(texels, 1),
            "median": float(np.median(allerr)), "p95": float(np.percentile(allerr, 95)),
            "levels": [{"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "texels": int(e.size)}
                       for e in per],
            "lookup_median": float(np.median(le)), "lookup_p95": float(np.percentile(le, 95)),
            "lookup_level_rms": looks.level_rms(layers),
        })
        print(f"   {c.name:40s} cpu {b.seconds:7.2f} s  median {rows[-1]['median']:.2%}  p95 {rows[-1]['p95']:.2%}"
              f"  lookup {rows[-1]['lookup_median']:.2%} / {rows[-1]['lookup_p95']:.2%}", flush=True)
    return {"zone": zone_name, "tod": tod, "ref_spp": ref_spp, "ref_noise": ref_noise(ref),
            "ref_cpu": ref.seconds, "rows": rows, "minutes": (time.perf_counter() - t0) / 60,
            "load": list(os.getloadavg())}


def cheapest_meeting_aim(reports: list[dict], median=0.01, p95=0.05) -> list[tuple[str, float, bool, bool]]:
    """Candidates by total CPU time over the zones, whether each meets the aim in every zone, and
    in every zone by day (night left out: no sample count here reaches the aim at night)."""
    names = [r["name"] for r in reports[0]["rows"]]
    out = []
    for n in names:
        rows = [(rep["tod"], next(r for r in rep["rows"] if r["name"] == n)) for rep in reports]
        meets = [r["median"] <= median and r["p95"] <= p95 for _, r in rows]
        by_day = [m for (tod, _), m in zip(rows, meets, strict=True) if tod != "night"]
        out.append((n, sum(r["cpu"] for _, r in rows), all(meets), bool(by_day) and all(by_day)))
    return sorted(out, key=lambda x: x[1])


def run(workdir: Path, zones=ZONES, out_dir: Path | None = None, quick: bool = False, only=None) -> str:
    from .accuracy_report import write_final_report

    if not zones:
        known = ", ".join(f"{z}:{t}" for z, t in ZONES)
        raise SystemExit(f"no zone to run: --zones takes names or zone:tod of {known}")
    worker = find_worker()
    out_dir = out_dir or repo_root() / "docs" / "results"
    create_examples(workdir / "assets")
    start = time.perf_counter()
    reports = []
    for zone, tod in zones:
        print(f"-- {zone} ({tod})", flush=True)
        reports.append(run_zone(worker, workdir / "assets" / "zones", zone, tod, workdir, quick, only))
        # after every zone, so that a long run cut short keeps what it measured
        path = write_final_report(reports, cheapest_meeting_aim(reports), out_dir,
                                  (time.perf_counter() - start) / 60, quick)
        (out_dir / "accuracy-final.json").write_text(json.dumps(reports, indent=1) + "\n")
    return path.read_text()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.accuracy_final", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--zones", help="comma-separated zone names or zone:tod, in this order "
                   "(default: all of make bench-accuracy's)")
    p.add_argument("--tods", help="comma-separated times of day to keep (default: all)")
    p.add_argument("--out", type=Path, help="report folder (default: docs/results)")
    p.add_argument("--quick", action="store_true", help="a 4,096-sample reference (twice the error of the full run's)")
    p.add_argument("--only", help="candidates to run, by name, separated by ';' (default: all)")
    p.add_argument("--report-from", type=Path, help="an accuracy-final.json: write its report again, bake nothing")
    p.add_argument("--minutes", type=float, default=0.0, help="with --report-from: the run's minutes, for the report")
    args = p.parse_args(argv)
    zones = ZONES
    if args.zones:  # names (every time of day of the zone) or zone:tod, run in the order given
        want = args.zones.split(",")
        zones = tuple(z for w in want for z in ZONES if w in (z[0], f"{z[0]}:{z[1]}"))
    if args.tods:
        zones = tuple(z for z in zones if z[1] in args.tods.split(","))
    if args.report_from:  # write the report again from a run's JSON (no baking)
        from .accuracy_report import write_final_report

        reports = json.loads(args.report_from.read_text())
        out = args.out or args.report_from.parent
        print(write_final_report(reports, cheapest_meeting_aim(reports), out, args.minutes, args.quick).read_text())
        return 0
    with tempfile.TemporaryDirectory(prefix="bakefarm-accuracy-final-") as work:
        print(run(Path(work), zones, args.out, args.quick, args.only.split(";") if args.only else None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
