"""Where a lighting's noise comes from: the light and the variance of the baker's estimate at
random free-space points of a zone, split by what lights them and by bounce.

Each part is the same points baked with part of the lighting or of the path (the zone's own
job defaults, ``bakefarm.estimators.IRRADIANCE_DEFAULTS`` included, and ``--set`` on top):
``all``; ``no emitters`` (``skip_emissive``: local lights and sky); ``emitters and sky`` (no
point or spot lights); the same with at most 1 and 2 bounces (``max_bounces``: the first
hit's next event is bounce 1). Light = the sum over the points of the luminance, variance =
the sum of the squared stated standard errors, over the points valid (free) in every part. The
variance of the whole is about the sum of its parts' (their estimates share numbers, so not
exactly).

    python -m bakefarm_tools.bench.light_variance --zone harbour --tod night [--points 60] [--samples 1024]
        [--height 1.0] [--set '{"emitters_by_contribution": false}']

``--versus JSON``: instead of the parts, the whole at the same points with and without these
settings (on top of ``--set``): per point the relative standard error (stated se over the
light), its median, p90 and p95 over the points free in both, the median ratio of the variances,
the summed relative variances' ratio, and the worker's seconds of each. The benchmark metric is
relative per texel, so this is what a setting does to it; the parts' sums are absolute, which
the brightest points rule.

    python -m bakefarm_tools.bench.light_variance --zone harbour --tod night --points 120 --samples 4096
        --versus '{"connected_vertices": 0}'
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from ..examples import create_examples
from ..reference.points import baker_points, job_for_zone
from .accuracy import LUMA

__all__ = ["PARTS", "part_job", "shares", "relative_errors", "main"]

#: name -> (lighting without local lights, settings on top of the job's)
PARTS = {
    "all": (False, {}),
    "no emitters": (False, {"skip_emissive": True}),
    "emitters and sky": (True, {}),
    "emitters and sky, 1 bounce": (True, {"max_bounces": 1}),
    "emitters and sky, 2 bounces": (True, {"max_bounces": 2}),
    "no emitters, 1 bounce": (False, {"skip_emissive": True, "max_bounces": 1}),
}


def part_job(job: dict, part: str, extra: dict | None = None) -> dict:
    """The job of one part (a copy; ``job`` is left as it was)."""
    no_local, settings = PARTS[part]
    out = copy.deepcopy(job)
    if no_local:
        out["lighting"]["point_lights"] = []
        out["lighting"]["spot_lights"] = []
    out["settings"] = {**out["settings"], **(extra or {}), **settings}
    return out


def shares(results: dict, base: str = "all") -> dict:
    """Per part: light and variance summed over the points valid in every part, and their shares
    of ``base``'s. ``results``: part -> {"mean": (n, 3), "stderr": (n, 3), "valid": (n,)}."""
    ok = np.logical_and.reduce([np.asarray(r["valid"]) >= 0.999 for r in results.values()])
    out = {}
    for name, r in results.items():
        light = float((np.asarray(r["mean"])[ok] @ LUMA).sum())
        variance = float(((np.asarray(r["stderr"])[ok] @ LUMA) ** 2).sum())
        out[name] = {"light": light, "variance": variance, "points": int(ok.sum())}
    for row in out.values():
        row["light_share"] = row["light"] / out[base]["light"] if out[base]["light"] > 0 else float("nan")
        row["variance_share"] = row["variance"] / out[base]["variance"] if out[base]["variance"] > 0 else float("nan")
    return out


def relative_errors(results: dict, base: str) -> dict:
    """Per setting: quantiles of the relative standard error over the points free in all, and its
    variance against ``base``'s. ``results``: name -> {"mean", "stderr", "valid"} as in shares."""
    ok = np.logical_and.reduce([np.asarray(r["valid"]) >= 0.999 for r in results.values()])
    def rel_var(r):
        light = np.asarray(r["mean"])[ok] @ LUMA
        return ((np.asarray(r["stderr"])[ok] @ LUMA) / np.where(light > 0, light, np.inf)) ** 2
    base_var = rel_var(results[base])
    out = {}
    for name, r in results.items():
        v = rel_var(r)
        rel = np.sqrt(v)
        out[name] = {"points": int(ok.sum()), "median": float(np.median(rel)), "p90": float(np.percentile(rel, 90)),
                     "p95": float(np.percentile(rel, 95)),
                     "variance_ratio_median": float(np.median(v[base_var > 0] / base_var[base_var > 0])),
                     "summed_ratio": float(v.sum() / base_var.sum()) if base_var.sum() > 0 else float("nan")}
    return out


def _points(zone, n: int, height: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    b = zone.bounds
    return np.column_stack([rng.uniform(b.x0, b.x1, n), np.full(n, height), rng.uniform(b.z0, b.z1, n)])


def _bake(args, jobs_of) -> dict:
    """The random points of ``args``' zone baked once per job of ``jobs_of(job)`` (name -> job),
    ``job`` the zone's own at ``args.tod``."""
    from bakefarm.zones import load_lighting, load_zone

    worker = os.environ.get("BAKEFARM_WORKER", "build/baker-worker/bakefarm-worker")
    with tempfile.TemporaryDirectory(prefix="light-variance-") as tmp:
        create_examples(Path(tmp) / "assets")
        zone = load_zone(Path(tmp) / "assets" / "zones" / args.zone)
        job = job_for_zone(zone, load_lighting(zone, args.tod))
        points = _points(zone, args.points, args.height, args.seed)
        return {name: baker_points(worker, j, points, args.samples, Path(tmp), tag=f"run{i}")
                for i, (name, j) in enumerate(jobs_of(job).items())}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.light_variance",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--zone", default="harbour", help="an example zone (default harbour)")
    p.add_argument("--tod", default="night", help="its time of day (default night)")
    p.add_argument("--points", type=int, default=60, help="random points over the zone (default 60)")
    p.add_argument("--samples", type=int, default=1024, help="samples a point (default 1024)")
    p.add_argument("--height", type=float, default=1.0, help="metres above y = 0 (default 1)")
    p.add_argument("--seed", type=int, default=5, help="of the points (default 5)")
    p.add_argument("--set", default="{}", help="JSON job settings on top of the defaults, e.g. '{\"x\": true}'")
    p.add_argument("--versus", help="JSON settings: the whole with and without them (relative errors), not the parts")
    args = p.parse_args(argv)
    extra = json.loads(args.set)
    if args.versus:
        return _versus(args, extra, json.loads(args.versus))
    results = _bake(args, lambda job: {part: part_job(job, part, extra) for part in PARTS})
    rows = shares(results)
    print(f"{args.zone} {args.tod}: {args.points} points at {args.height} m, {args.samples} samples, settings "
          f"{json.dumps(extra)}; {rows['all']['points']} free in every part")
    print("| part | light | variance | light share | variance share |\n|---|---:|---:|---:|---:|")
    for name, r in rows.items():
        print(f"| {name} | {r['light']:.4f} | {r['variance']:.3e} | {100 * r['light_share']:.0f} % | "
              f"{100 * r['variance_share']:.0f} % |")
    return 0


def _versus(args, extra: dict, versus: dict) -> int:
    names = {"defaults": extra, json.dumps(versus): {**extra, **versus}}
    results = _bake(args, lambda job: {name: part_job(job, "all", s) for name, s in names.items()})
    rows = relative_errors(results, "defaults")
    print(f"{args.zone} {args.tod}: {args.points} points at {args.height} m, {args.samples} samples, settings "
          f"{json.dumps(extra)}; {rows['defaults']['points']} free in both")
    print("| settings | relative se median | p90 | p95 | variance / defaults (median) | summed | seconds |\n"
          "|---|---:|---:|---:|---:|---:|---:|")
    for name, r in rows.items():
        print(f"| {name} | {100 * r['median']:.2f} % | {100 * r['p90']:.2f} % | {100 * r['p95']:.2f} % | "
              f"{r['variance_ratio_median']:.3f} | {r['summed_ratio']:.3f} | {results[name]['seconds']:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
