"""Light sampling (issue 13 item 4), part of ``make bench-accuracy``: next-event estimation of
emissive triangles and importance sampling of an envmap sky (the default, ``sample_emitters``)
against finding them by chance hits only (``sample_emitters: false``, the estimator before), on
an example zone at noon, at a low sun (dawn, 8 degrees), at night (emissive signs, point and spot
lights) and under an HDR envmap sky with a sun in it (written by this benchmark; the examples have
no envmap). Per case: error against CPU time and the convergence slope (error against samples,
log-log) of both, on the sub-zone of ``bakefarm_tools.bench.accuracy`` (64 m, 7 levels, one worker
run, 2 threads, the same error metric against a 2048-sample reference of another seed), and the
bias of the default against Mitsuba 3 at free-space points (the agreement statistics of
tests/test_reference_agreement.py).

    python -m bakefarm_tools.bench.light_sampling [--cases harbour-night,...] [--out docs/results] [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bakefarm.bake import find_worker, repo_root
from bakefarm.zones import load_lighting, load_zone

from ..examples import create_examples
from .accuracy import OVERHEAD, REF_SEED, REF_SPP, THREADS, Reference, bake_subzone, slope, subzone, time_at_error

NAME = "light_sampling"
CASES = (("harbour", "noon"), ("harbour", "dawn"), ("harbour", "night"), ("harbour", "hdr"))
SPP = (16, 32, 64, 128, 256, 512)
VARIANTS = {"next event + MIS (default)": {}, "chance hits only": {"sample_emitters": False}}
DEFAULT, PLAIN = list(VARIANTS)
POINTS = 300


def write_hdr_sky(zone_dir: Path, width: int = 512, height: int = 256) -> None:
    """lighting/hdr.toml: no analytic sun; a lat-long EXR sky (the noon gradient above the horizon,
    dim ground below) with a sun disc of 1.5 degrees radius at 35 degrees elevation, azimuth 200,
    about 330 W/m^2 on a surface facing it."""
    import OpenImageIO as oiio

    v = (np.arange(height) + 0.5) / height * math.pi
    u = (np.arange(width) + 0.5) / width * 2 * math.pi
    theta, phi = np.meshgrid(v, u, indexing="ij")
    y = np.cos(theta)
    zen, hor, gnd = np.array([14.0, 22.0, 40.0]), np.array([30.0, 34.0, 38.0]), np.array([16.0, 15.0, 13.0])
    img = np.where(y[..., None] < 0, gnd, hor + (zen - hor) * np.clip(y, 0, 1)[..., None])
    # Direction of each texel: azimuth clockwise from north (-z), x east; the sun's the same way.
    d = np.stack([np.sin(theta) * np.sin(phi), y, -np.sin(theta) * np.cos(phi)], -1)
    el, az = math.radians(35.0), math.radians(200.0)
    sun = np.array([math.cos(el) * math.sin(az), math.sin(el), -math.cos(el) * math.cos(az)])
    radius = math.radians(1.5)
    disc = (d @ sun) >= math.cos(radius)
    img[disc] = np.array([1.0, 0.96, 0.9]) * 330.0 / (math.pi * radius**2)
    path = zone_dir / "lighting" / "hdr_sky.exr"
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(width, height, 3, oiio.FLOAT))
    out.write_image(img.astype(np.float32))
    out.close()
    (zone_dir / "lighting" / "hdr.toml").write_text(
        "# HDR sky with its sun in the map (bakefarm_tools.bench.light_sampling)\n"
        '[sky]\ntype = "envmap"\npath = "lighting/hdr_sky.exr"\nscale = 1.0\nrotation = 0.0\n'
    )


def mitsuba_bias(worker, zone_dir: Path, tod: str, work: Path, quick: bool) -> dict | None:
    from ..reference.agreement import run_case, zone_case
    from ..reference.mitsuba_ref import mitsuba_available

    if not mitsuba_available():
        return None
    job, points = zone_case(zone_dir, tod, n=POINTS)
    spp = 256 if quick else 1024
    r = run_case(worker, job, points, work / "mitsuba", spp, spp)
    s = r["stats"]
    return {k: s[k] for k in ("points", "rel_bias", "rel_bias_se", "bias_z", "rms_z", "frac_abs_z_gt3")} | {
        "spp": spp,
        "baker_seconds": r["stats"]["baker_seconds"],
        "mitsuba_seconds": r["stats"]["mitsuba_seconds"],
    }


def run_case(worker, assets: Path, zone_name: str, tod: str, work: Path, quick: bool) -> dict:
    t0 = time.perf_counter()
    zone = load_zone(assets / zone_name)
    lighting = load_lighting(zone, tod).to_job()
    zb = subzone(zone)
    work = work / f"{zone_name}-{tod}"
    spp_list = SPP[:4] if quick else SPP
    OVERHEAD["seconds"] = 0.0
    OVERHEAD["seconds"] = bake_subzone(worker, zb, lighting, 1, {}, work, "overhead", repeats=3).seconds
    ref_spp = 512 if quick else REF_SPP
    ref = Reference(bake_subzone(worker, zb, lighting, ref_spp, {}, work, "ref", seed=REF_SEED))
    curves, by_spp, rays = {}, {}, {}
    for spp in spp_list:  # the variants alternate: a change of the machine's load hits both
        for name, settings in VARIANTS.items():
            b = bake_subzone(worker, zb, lighting, spp, settings, work, f"{name.split()[0]}-{spp}")
            e = ref.error(b)
            curves.setdefault(name, []).append((b.seconds, e))
            by_spp.setdefault(name, []).append((spp, e))
            rays.setdefault(name, []).append((spp, b.rays))
    slopes = {k: slope([p[0] for p in v], [p[1] for p in v]) for k, v in by_spp.items()}
    # Time the chance-hit estimator needs for the error the default reaches at each sample count.
    speedups = []
    for (spp, e), (t, _) in zip(by_spp[DEFAULT], curves[DEFAULT], strict=False):
        tp = time_at_error(curves[PLAIN], e)
        speedups.append((spp, e, (tp / t) if tp else None))
    return {
        "zone": zone_name,
        "tod": tod,
        "ref_spp": ref_spp,
        "overhead": OVERHEAD["seconds"],
        "curves": curves,
        "by_spp": by_spp,
        "rays": rays,
        "slopes": slopes,
        "speedups": speedups,
        "mitsuba": mitsuba_bias(worker, assets / zone_name, tod, work, quick),
        "minutes": (time.perf_counter() - t0) / 60,
    }


def chart(path: Path, results: list[dict], key: str, xlabel: str) -> None:
    from .accuracy_report import _plt

    plt = _plt()
    from matplotlib.ticker import NullFormatter

    fig, axes = plt.subplots(1, len(results), figsize=(3.4 * len(results), 3.6), squeeze=False)
    for ax, r in zip(axes[0], results, strict=False):
        for name, style in ((DEFAULT, "o-"), (PLAIN, "s--")):
            pts = sorted(r[key][name])
            label = f"{name.split(' (')[0]} ({r['slopes'][name]:+.2f})" if key == "by_spp" else name.split(" (")[0]
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], style, ms=3, label=label)
        ax.set_title(f"{r['zone']} {r['tod']}", fontsize=9)
        ax.xaxis.set_minor_formatter(NullFormatter())  # the decades only: minor labels overlap
        ax.set_xlabel(xlabel, fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("relative RMS error")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(results: list[dict], out_dir: Path, minutes: float, quick: bool, load: tuple) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    chart(out_dir / "accuracy-light-sampling-error-time.png", results, "curves", "CPU s, 2 threads")
    chart(out_dir / "accuracy-light-sampling-convergence.png", results, "by_spp", "samples per texel")
    lines = [
        "# Light sampling: next-event estimation of emitters and envmap skies",
        "",
        f"Generated by `make bench-accuracy` (`python -m bakefarm_tools.bench.light_sampling"
        f"{' --quick' if quick else ''}`) in {minutes:.1f} min on {os.cpu_count()} cores, load average "
        f"{load[0]:.1f} before and {load[1]:.1f} after (CPU times of a loaded machine scatter; the two variants "
        "alternate in the same run, so their ratios hold). "
        "The sub-zone of the accuracy benchmark (64 m, 1 m texels, 7 levels, one worker run, "
        f"{THREADS} threads, CPU time less the same run at 1 sample), error: per-texel relative RMS error "
        f"of the luminance against a {results[0]['ref_spp']}-sample reference of the default with another "
        "seed (its variance subtracted). Both variants are unbiased, so they converge to the same reference. "
        "Emitters are sampled at a vertex with the probability of their power's share of emitters, sun and sky "
        "(at least 0.1: by day, 0.1).",
        "",
        "![error vs time](accuracy-light-sampling-error-time.png)",
        "",
        "![convergence](accuracy-light-sampling-convergence.png)",
        "",
        "| case | variant | slope | (samples, error, CPU s) |",
        "|---|---|---|---|",
    ]
    for r in results:
        for name in VARIANTS:
            pts = ", ".join(
                f"({s}, {100 * e:.1f} %, {t:.2f})"
                for (s, e), (t, _) in zip(r["by_spp"][name], r["curves"][name], strict=False)
            )
            lines.append(f"| {r['zone']} {r['tod']} | {name} | {r['slopes'][name]:+.3f} | {pts} |")
    lines += [
        "",
        "Speed-up at equal error: the CPU time chance hits need (log-log fit of their curve) for the "
        "error the default reaches, over the default's time (n/a outside the span of the curve):",
        "",
        "| case | " + " | ".join(f"{s} spp" for s, _, _ in results[0]["speedups"]) + " |",
        "|---|" + "---|" * len(results[0]["speedups"]),
    ]
    for r in results:
        lines.append(
            f"| {r['zone']} {r['tod']} | " + " | ".join(f"{x:.1f}x" if x else "n/a" for _, _, x in r["speedups"]) + " |"
        )
    lines += [
        "",
        "Error of chance hits over the error of the default at the same samples per texel:",
        "",
        "| case | " + " | ".join(f"{s} spp" for s, _ in results[0]["by_spp"][DEFAULT]) + " |",
        "|---|" + "---|" * len(results[0]["by_spp"][DEFAULT]),
    ]
    for r in results:
        ratios = [
            p / d if d > 0 else float("nan")
            for (_, d), (_, p) in zip(r["by_spp"][DEFAULT], r["by_spp"][PLAIN], strict=True)
        ]
        lines.append(f"| {r['zone']} {r['tod']} | " + " | ".join(f"{x:.1f}" for x in ratios) + " |")
    lines += [
        "",
        "## Bias of the default against Mitsuba 3",
        "",
        f"{POINTS} candidate points of the zone (tests/test_reference_agreement.py's zone case: delta sun, "
        "hard-edged spots), both renderers at the same samples per point; relative bias of the summed "
        "luminance with its standard error, rms of the per-point z (1 for perfect agreement).",
        "",
        "| case | points | spp | relative bias | z | rms z | abs z > 3 |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        m = r["mitsuba"]
        if m:
            lines.append(
                f"| {r['zone']} {r['tod']} | {m['points']} | {m['spp']} | {100 * m['rel_bias']:+.2f} % "
                f"+- {100 * m['rel_bias_se']:.2f} % | {m['bias_z']:+.2f} | {m['rms_z']:.2f} | "
                f"{100 * m['frac_abs_z_gt3']:.1f} % |"
            )
    path = out_dir / "accuracy-light-sampling.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def run(workdir: Path, cases=CASES, out_dir: Path | None = None, quick: bool = False) -> str:
    start = time.perf_counter()
    worker = find_worker()
    out_dir = out_dir or repo_root() / "docs" / "results"
    create_examples(workdir / "assets")
    zones = workdir / "assets" / "zones"
    for zone in {z for z, _ in cases}:
        write_hdr_sky(zones / zone)
    results = []
    load_before = os.getloadavg()[0]
    for zone, tod in cases:
        print(f"-- light sampling: {zone} ({tod})", flush=True)
        results.append(run_case(worker, zones, zone, tod, workdir, quick))
        print(f"   done in {results[-1]['minutes']:.1f} min", flush=True)
    load = (load_before, os.getloadavg()[0])
    return write_report(results, out_dir, (time.perf_counter() - start) / 60, quick, load).read_text()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bakefarm_tools.bench.light_sampling",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--cases", help="comma-separated zone-tod (default: " + ",".join(f"{z}-{t}" for z, t in CASES) + ")")
    p.add_argument("--out", type=Path, help="report folder (default: docs/results)")
    p.add_argument("--quick", action="store_true", help="fewer samples (a smoke run, not for the record)")
    args = p.parse_args(argv)
    cases = CASES if not args.cases else tuple(tuple(c.split("-", 1)) for c in args.cases.split(","))
    with tempfile.TemporaryDirectory(prefix="bakefarm-light-sampling-") as work:
        print(run(Path(work), cases, args.out, args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
