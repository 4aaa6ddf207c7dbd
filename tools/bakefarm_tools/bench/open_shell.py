"""The baker against Mitsuba on an open-shell courtyard (issue 13, item 3 and its acceptance line
"bias against Mitsuba on an open-shell agreement scene < 1 %").

The scene, the points and what each Mitsuba reference computes are in
:mod:`bakefarm_tools.reference.open_shell`. Every baker rule (``paired``, the default;
``two_sided``; ``w_only``; ``paired`` with the texel rule at 0.3 and 0.5) is compared with every
reference at the reachable points the baker declares valid (valid > 0): the mean relative
difference of luminance with its standard error (both renderers' noise), overall and per region,
and how many reachable points each rule declares invalid (they would be filled). By day (sun and
constant sky) and at night (an emissive panel over the tube, sampled by the baker at p).

``python -m bakefarm_tools.bench.open_shell [--samples N] [--step M]`` prints the Markdown report
(docs/results.md, "Open-shell agreement with Mitsuba (issue 13)"); the worker is found as for
``bakefarm bake`` (BAKEFARM_WORKER first). tests/test_agreement_open_shell.py runs the same on a
subset of the points at fewer samples.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bakefarm.bake import find_worker
from bakefarm_tools.reference import open_shell as scene

NAME = "open_shell"
# (validity, texel rule, sample_emitters) per case; the night case also without emitter sampling.
RULES = {
    "day": (
        ("paired", 1.0, True),
        ("two_sided", 1.0, True),
        ("w_only", 1.0, True),
        ("paired", 0.3, True),
        ("paired", 0.5, True),
    ),
    "night": (("paired", 1.0, True), ("w_only", 1.0, True), ("paired", 1.0, False), ("w_only", 1.0, False)),
}
NIGHT_REFERENCES = ("physical", "matched", "matched_w_only")
REGIONS = ("all", "outside", "tube", "roofless", "floorless")


def region_mask(points: np.ndarray, region: str) -> np.ndarray:
    """Points over a shell's footprint (inside it, or above it), or outside all footprints."""
    labels = scene.shell_of(points)
    if region == "all":
        return np.ones(len(points), dtype=bool)
    return labels == ("" if region == "outside" else region)


def measure(
    worker: Path,
    work: Path,
    samples: int,
    spp_mitsuba: int,
    points: np.ndarray,
    rules,
    references,
    case: str = "day",
    threads: int = 2,
    log=print,
) -> dict:
    """Baker estimates per rule, Mitsuba estimates per reference, and the comparison table."""
    obj = scene.scene_for(case, work / "scene")
    reach = scene.reachable(points)
    bakes, refs, seconds = {}, {}, {}
    for rule in rules:
        t = time.perf_counter()
        bakes[rule] = scene.bake_points(worker, obj, points, work, samples, rule, case, threads)
        seconds[f"baker {rule}"] = time.perf_counter() - t
        log(f"   {case}: baker {rule}: {seconds[f'baker {rule}']:.1f} s")
    for name in references:
        t = time.perf_counter()
        refs[name] = scene.mitsuba_points(obj, points, work, spp_mitsuba, scene.REFERENCES[name], case)
        seconds[f"mitsuba {name}"] = time.perf_counter() - t
        log(f"   {case}: mitsuba {name}: {seconds[f'mitsuba {name}']:.1f} s")
    table = {}
    for key, b in bakes.items():
        valid = b["valid"] > 0
        row = {"reachable_invalid": int((reach & ~valid).sum()), "unreachable_valid": int((~reach & valid).sum())}
        for name, m in refs.items():
            for region in REGIONS:
                row[(name, region)] = scene.relative_bias(b, m, reach & valid & region_mask(points, region))
        table[key] = row
    return {"table": table, "bakes": bakes, "refs": refs, "reachable": reach, "seconds": seconds, "case": case}


def rule_label(rule: tuple) -> str:
    validity, fraction, emitters = rule
    return validity + (f" + texel rule {fraction:g}" if fraction < 1 else "") + ("" if emitters else ", no emitter NEE")


# By day a point's relative error is about 1 %, at night up to 20 % (chance hits of the lamp):
# there the mean of per-point ratios is biased by its noisy denominators (+ var / mean^2), so the
# night tables give the ratio of sums, sum(baker - reference) / sum(reference).
METRIC = {"day": ("bias", "mean relative difference"), "night": ("ratio_bias", "ratio of sums")}


def _cell(x: dict, key: str) -> str:
    return f"{100 * x[key]:+.2f} ± {100 * x[key + '_se']:.2f} ({x['points']})" if x["points"] else "-"


def report(result: dict, points: np.ndarray, samples: int, spp_mitsuba: int) -> str:
    reach = result["reachable"]
    key, metric = METRIC[result["case"]]
    lines = [
        f"{result['case']}: {len(points)} points ({int(reach.sum())} reachable), baker {samples} samples, "
        f"Mitsuba {spp_mitsuba} samples a point.",
        "",
    ]
    for name in result["refs"]:
        lines += [
            f"{result['case']}, against `{name}` {scene.REFERENCES[name]} (validity, two-sided BSDF, emitter "
            f"sampling at p): {metric} of luminance, % ± standard error (points)",
            "",
            "| baker rule | reachable declared invalid | " + " | ".join(REGIONS) + " |",
            "|---|---:|" + "---:|" * len(REGIONS),
        ]
        for rule, row in result["table"].items():
            cells = " | ".join(_cell(row[(name, r)], key) for r in REGIONS)
            lines.append(f"| {rule_label(rule)} | {row['reachable_invalid']} | {cells} |")
        lines.append("")
    unreach = {rule_label(r): row["unreachable_valid"] for r, row in result["table"].items()}
    lines.append(f"Unreachable points (inside the closed and the floorless box) counted valid: {unreach}")
    return "\n".join(lines)


def run(workdir: Path, samples: int = 4096, spp_mitsuba: int = 4096, step: float = 1.4, cases=("day", "night")) -> str:
    worker = find_worker()
    load0, start = os.getloadavg()[0], time.perf_counter()
    points = scene.grid_points(step)
    parts = []
    for case in cases:
        refs = tuple(scene.REFERENCES) if case == "day" else NIGHT_REFERENCES
        result = measure(worker, workdir, samples, spp_mitsuba, points, RULES[case], refs, case)
        parts.append(report(result, points, samples, spp_mitsuba))
    minutes = (time.perf_counter() - start) / 60
    parts.append(f"Worker {worker}; {minutes:.1f} min, load average {load0:.1f} -> {os.getloadavg()[0]:.1f}.")
    return "\n\n".join(parts)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bakefarm_tools.bench.open_shell",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--samples", type=int, default=4096, help="samples a point, baker and Mitsuba (default 4096)")
    p.add_argument("--step", type=float, default=1.4, help="grid spacing in metres (default 1.4)")
    p.add_argument("--cases", default="day,night", help="comma-separated: day, night (default both)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bakefarm-open-shell-") as work:
        print(run(Path(work), args.samples, args.samples, args.step, tuple(args.cases.split(","))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
