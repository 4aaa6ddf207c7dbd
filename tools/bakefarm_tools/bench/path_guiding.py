"""Path guiding at night (issue 13): the guided first direction (``estimator: "guided"``,
baker-worker/src/bake/guiding.h) against the path tracer (the default) in the same run, on the
sub-zone of ``bakefarm_tools.bench.light_sampling`` (64 m, 7 levels, one worker run per bake,
2 threads): per-texel error against samples and CPU time, the speed-up at equal error, the load
average before and after. By day (``--cases harbour-noon``) the same, for what guiding costs.

Variants: ``path`` (the default), ``path+lights`` (``lights_by_contribution``: a vertex picks its
local light by its contribution there, light_pick.h), ``path+lights+emitters`` (and
``emitters_by_contribution``: an emissive triangle by its cluster's distance, lights.h; the planner's
defaults), ``path+lights+connect`` and ``path+lights+emitters+connect`` (and ``light_connections``,
integrators.h), ``path+lights+emitters+connect+vN`` (and ``connected_vertices`` N: the light's point
also connected to the path's first N surface points; N = 3 the planner's defaults), ``guided``,
``guided+lights``. Errors are of
the luminance per free-space texel against a reference of another seed (``--ref``, by default
guided+lights, at ``--ref-spp``; every variant is unbiased; its variance is subtracted from the RMS
error): relative RMS (the accuracy benchmark's metric) and the median and p95 of the relative
absolute error (which still holds the reference's own noise: its median stated error is printed).

    python -m bakefarm_tools.bench.path_guiding [--cases harbour-night,harbour-noon] [--spp 64,256,1024]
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
from bakefarm.zones import load_lighting, load_zone

from ..examples import create_examples
from .accuracy import LUMA, OVERHEAD, REF_SEED, Reference, bake_subzone, subzone, time_at_error

LIGHTS = {"lights_by_contribution": True}
VARIANTS = {
    "path": {},
    "path+lights": LIGHTS,
    "path+lights+emitters": {**LIGHTS, "emitters_by_contribution": True},
    "path+lights+connect": {**LIGHTS, "light_connections": True},
    "path+lights+emitters+connect": {**LIGHTS, "emitters_by_contribution": True, "light_connections": True},
    **{f"path+lights+emitters+connect+v{n}": {**LIGHTS, "emitters_by_contribution": True, "light_connections": True,
                                              "connected_vertices": n} for n in (1, 2, 3)},
    "guided": {"estimator": "guided"},
    "guided+lights": {"estimator": "guided", **LIGHTS},
}
PATH = "path"  # the default, the baseline of every speed-up


def texel_errors(ref: Reference, bake) -> np.ndarray:
    """Relative absolute error of every free texel of every level."""
    out = []
    for k, lv in enumerate(bake.levels):
        m = ref.mask[k]
        d = np.abs(lv["value"] @ LUMA - ref.lum[k]) / ref.scale[k]
        out.append(d[m])
    return np.concatenate(out)


def stated_error(ref: Reference, bake) -> float:
    """Median stated relative standard error of the luminance over the free texels."""
    out = []
    for k, lv in enumerate(bake.levels):
        m = ref.mask[k]
        out.append((lv["se"] @ LUMA)[m] / ref.scale[k][m])
    return float(np.median(np.concatenate(out)))


def run_case(
    worker, zones: Path, zone_name: str, tod: str, work: Path, spp_list, ref_spp: int, variants: list, ref_variant: str
) -> dict:
    zone = load_zone(zones / zone_name)
    lighting = load_lighting(zone, tod).to_job()
    zb = subzone(zone)
    work = work / f"{zone_name}-{tod}"
    OVERHEAD["seconds"] = 0.0
    OVERHEAD["seconds"] = bake_subzone(worker, zb, lighting, 1, {}, work, "overhead", repeats=3).seconds
    ref_bake = bake_subzone(worker, zb, lighting, ref_spp, VARIANTS[ref_variant], work, "ref", seed=REF_SEED)
    ref = Reference(ref_bake)
    ref_se = np.concatenate([np.sqrt(s)[m] / sc[m] for s, m, sc in zip(ref.se2, ref.mask, ref.scale, strict=True)])
    rows = {name: [] for name in variants}
    for spp in spp_list:  # the variants alternate: a change of the machine's load hits all
        for name in variants:
            b = bake_subzone(worker, zb, lighting, spp, VARIANTS[name], work, f"{name}-{spp}")
            e = texel_errors(ref, b)
            rows[name].append(
                {
                    "spp": spp,
                    "cpu": b.seconds,
                    "rays": b.rays,
                    "rms": ref.error(b),
                    "median": float(np.median(e)),
                    "p95": float(np.percentile(e, 95)),
                    "stated": stated_error(ref, b),
                }
            )
            r = rows[name][-1]
            print(
                f"   {name:16s} {spp:5d} spp: CPU {r['cpu']:7.1f} s, rms {100 * r['rms']:6.2f} %, "
                f"median {100 * r['median']:6.2f} %, p95 {100 * r['p95']:6.2f} %, stated {100 * r['stated']:6.2f} %",
                flush=True,
            )
    speedups = {}
    for name in variants:
        if name == PATH or PATH not in rows:
            continue
        for r in rows[name]:
            t = time_at_error([(x["cpu"], x["rms"]) for x in rows[PATH]], r["rms"])
            speedups.setdefault(name, []).append((r["spp"], (t / r["cpu"]) if t else None))
    return {
        "zone": zone_name,
        "tod": tod,
        "ref_spp": ref_spp,
        "ref_variant": ref_variant,
        "ref_cpu": ref_bake.seconds,
        "ref_median_se": float(np.median(ref_se)),
        "overhead": OVERHEAD["seconds"],
        "rows": rows,
        "speedups": speedups,
    }


def report(results: list[dict], load: tuple[float, float], minutes: float) -> str:
    lines = [
        f"path guiding: {minutes:.1f} min on {os.cpu_count()} cores, load average {load[0]:.1f} before, "
        f"{load[1]:.1f} after",
        "",
    ]
    for r in results:
        lines += [
            f"{r['zone']} {r['tod']}: reference {r['ref_variant']} {r['ref_spp']} spp (seed {REF_SEED}, CPU "
            f"{r['ref_cpu']:.0f} s, median stated error {100 * r['ref_median_se']:.2f} %), overhead "
            f"{r['overhead']:.2f} s subtracted",
            "",
            "| variant | spp | CPU s | rays | rel. RMS | median | p95 | median stated |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, xs in r["rows"].items():
            for x in xs:
                lines.append(
                    f"| {name} | {x['spp']} | {x['cpu']:.1f} | {x['rays']:,} | {100 * x['rms']:.2f} % | "
                    f"{100 * x['median']:.2f} % | {100 * x['p95']:.2f} % | {100 * x['stated']:.2f} % |"
                )
        lines += [
            "",
            "CPU time the path tracer needs for a variant's error (log-log fit of its curve) over the variant's:",
        ]
        for name, sp in r["speedups"].items():
            lines.append(f"- {name}: " + ", ".join(f"{s} spp {x:.2f}x" if x else f"{s} spp n/a" for s, x in sp))
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bakefarm_tools.bench.path_guiding",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--cases", default="harbour-night", help="comma-separated zone-tod (default harbour-night)")
    p.add_argument("--spp", default="64,256,1024", help="samples per texel of the compared bakes")
    p.add_argument("--ref-spp", type=int, default=4096, help="samples per texel of the reference")
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated, of " + ", ".join(VARIANTS))
    p.add_argument("--ref", default="guided+lights", choices=list(VARIANTS), help="the reference's variant")
    args = p.parse_args(argv)
    cases = [tuple(c.split("-", 1)) for c in args.cases.split(",")]
    spp_list = [int(s) for s in args.spp.split(",")]
    variants = args.variants.split(",")
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        p.error(f"--variants: unknown {', '.join(unknown)} (known: {', '.join(VARIANTS)})")
    worker = find_worker()
    start = time.perf_counter()
    load_before = os.getloadavg()[0]
    print(f"load average {load_before:.1f}", flush=True)
    with tempfile.TemporaryDirectory(prefix="bakefarm-path-guiding-") as work:
        create_examples(Path(work) / "assets")
        results = []
        for zone, tod in cases:
            print(f"-- path guiding: {zone} ({tod})", flush=True)
            results.append(
                run_case(
                    worker,
                    Path(work) / "assets" / "zones",
                    zone,
                    tod,
                    Path(work),
                    spp_list,
                    args.ref_spp,
                    variants,
                    args.ref,
                )
            )
    print(report(results, (load_before, os.getloadavg()[0]), (time.perf_counter() - start) / 60))
    return 0


if __name__ == "__main__":
    sys.exit(main())
