"""The baker against Mitsuba on an open-shell courtyard (issue 13, item 3 and its acceptance line
"bias against Mitsuba on an open-shell agreement scene < 1 %").

The scene, the points and what each Mitsuba reference computes are in
:mod:`bakefarm_tools.reference.open_shell`. Every baker rule (``paired``, the default;
``two_sided``; ``w_only``; ``paired`` with the texel rule at 0.3 and 0.5) is compared with every
reference at the reachable points the baker declares valid (valid > 0): the mean relative
difference of luminance with its standard error (both renderers' noise), overall and per region,
and how many reachable points each rule declares invalid (they would be filled).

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
RULES = (("paired", 1.0), ("two_sided", 1.0), ("w_only", 1.0), ("paired", 0.3), ("paired", 0.5))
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
    rules=RULES,
    references=tuple(scene.REFERENCES),
    threads: int = 2,
    log=print,
) -> dict:
    """Baker estimates per rule, Mitsuba estimates per reference, and the comparison table."""
    obj = scene.write_scene(work / "scene")
    reach = scene.reachable(points)
    bakes, refs, seconds = {}, {}, {}
    for rule, fraction in rules:
        t = time.perf_counter()
        bakes[(rule, fraction)] = scene.bake_points(worker, obj, points, work, samples, rule, fraction, threads)
        seconds[f"baker {rule} {fraction:g}"] = time.perf_counter() - t
        log(f"   baker {rule} (texel rule {fraction:g}): {seconds[f'baker {rule} {fraction:g}']:.1f} s")
    for name in references:
        t = time.perf_counter()
        refs[name] = scene.mitsuba_points(obj, points, work, spp_mitsuba, scene.REFERENCES[name])
        seconds[f"mitsuba {name}"] = time.perf_counter() - t
        log(f"   mitsuba {name}: {seconds[f'mitsuba {name}']:.1f} s")
    table = {}
    for key, b in bakes.items():
        valid = b["valid"] > 0
        row = {"reachable_invalid": int((reach & ~valid).sum()), "unreachable_valid": int((~reach & valid).sum())}
        for name, m in refs.items():
            for region in REGIONS:
                row[(name, region)] = scene.relative_bias(b, m, reach & valid & region_mask(points, region))
        table[key] = row
    return {"table": table, "bakes": bakes, "refs": refs, "reachable": reach, "seconds": seconds}


def _cell(x: dict) -> str:
    return f"{100 * x['bias']:+.2f} ± {100 * x['bias_se']:.2f} ({x['points']})" if x["points"] else "-"


def report(result: dict, points: np.ndarray, samples: int, spp_mitsuba: int, load: tuple, minutes: float) -> str:
    reach = result["reachable"]
    lines = [
        f"{len(points)} points ({int(reach.sum())} reachable), baker {samples} samples, Mitsuba {spp_mitsuba} "
        f"samples a point; {minutes:.1f} min, load average {load[0]:.1f} -> {load[1]:.1f}.",
        "",
    ]
    for name in result["refs"]:
        lines += [
            f"Against `{name}` ({scene.REFERENCES[name]}): mean relative difference of luminance, % "
            "± standard error (points)",
            "",
            "| baker rule | reachable declared invalid | " + " | ".join(REGIONS) + " |",
            "|---|---:|" + "---:|" * len(REGIONS),
        ]
        for (rule, fraction), row in result["table"].items():
            label = rule + (f" + texel rule {fraction:g}" if fraction < 1 else "")
            cells = " | ".join(_cell(row[(name, r)]) for r in REGIONS)
            lines.append(f"| {label} | {row['reachable_invalid']} | {cells} |")
        lines.append("")
    unreach = {f"{r} {f:g}": row["unreachable_valid"] for (r, f), row in result["table"].items()}
    lines.append(f"Unreachable points (inside closed or floorless boxes) counted valid: {unreach}")
    return "\n".join(lines)


def run(workdir: Path, samples: int = 4096, spp_mitsuba: int = 4096, step: float = 1.4) -> str:
    worker = find_worker()
    load0, start = os.getloadavg()[0], time.perf_counter()
    points = scene.grid_points(step)
    result = measure(worker, workdir, samples, spp_mitsuba, points)
    load = (load0, os.getloadavg()[0])
    return report(result, points, samples, spp_mitsuba, load, (time.perf_counter() - start) / 60)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bakefarm_tools.bench.open_shell",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--samples", type=int, default=4096, help="samples a point, baker and Mitsuba (default 4096)")
    p.add_argument("--step", type=float, default=1.4, help="grid spacing in metres (default 1.4)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bakefarm-open-shell-") as work:
        print(run(Path(work), args.samples, args.samples, args.step))
    return 0


if __name__ == "__main__":
    sys.exit(main())
