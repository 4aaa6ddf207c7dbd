"""The slice denoiser (bakefarm_tools.denoise) measured: on the accuracy benchmark's sub-zone of an
example zone (64 m, 7 levels), the relative RMS error per texel of raw and denoised bakes at 16 to
256 samples against a 2048-sample reference of another seed, and the denoiser's bias: the relative
bias of the summed luminance over free-space texels, and the per-texel bias estimated from the
mean over ``SEEDS`` independent bakes (raw and denoised) against the reference, whose noise and
the bakes' (over the seeds) are subtracted. An analytic case: a sunlit infinite plane (A = rho E
sin(el) / 2 at every height), where any bias is the filter's.

    python -m bakefarm_tools.bench.denoise [--cases harbour-noon,...] [--quick]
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

from bakefarm.bake import find_worker
from bakefarm.zones import load_lighting, load_zone

from ..denoise import LUMA, denoise_level
from ..examples import create_examples
from .accuracy import OVERHEAD, REF_SEED, REF_SPP, Reference, bake_subzone, subzone

NAME = "denoise"
CASES = (("harbour", "noon"), ("harbour", "night"))
SPP = (16, 64, 256)
SEEDS = 4


def denoise_bake(bake) -> list[np.ndarray]:
    out = []
    for lv in bake.levels:
        se2 = (lv["var"] @ LUMA**2) / np.maximum(lv["n"], 1)
        out.append(denoise_level(lv["value"], lv["valid"], se2) @ LUMA)
    return out


def bias_stats(ref: Reference, means: list[np.ndarray], se2: list[np.ndarray]) -> dict:
    """Relative bias of the sum and RMS per-texel relative bias of ``means`` (per level, luminance,
    each the mean of independent bakes with squared standard errors ``se2``)."""
    num = den = sq = cnt = 0.0
    for k, m in enumerate(means):
        mask = ref.mask[k]
        d = (m - ref.lum[k])[mask]
        num += float(d.sum())
        den += float(ref.lum[k][mask].sum())
        sq += float((((d**2) - se2[k][mask] - ref.se2[k][mask]) / ref.scale[k][mask] ** 2).sum())
        cnt += int(mask.sum())
    return {"sum": num / den if den else 0.0, "texel": math.sqrt(max(sq, 0.0) / max(cnt, 1))}


def run_case(worker, zones: Path, zone_name: str, tod: str, work: Path, quick: bool) -> dict:
    zone = load_zone(zones / zone_name)
    lighting = load_lighting(zone, tod).to_job()
    zb = subzone(zone)
    work = work / f"{zone_name}-{tod}"
    OVERHEAD["seconds"] = 0.0
    ref = Reference(bake_subzone(worker, zb, lighting, 512 if quick else REF_SPP, {}, work, "ref", seed=REF_SEED))
    rows = []
    for spp in SPP[:2] if quick else SPP:
        raw_sum, den_sum, raw_sq, den_sq, err_raw, err_den = None, None, None, None, [], []
        for s in range(SEEDS):
            b = bake_subzone(worker, zb, lighting, spp, {}, work, f"s{spp}-{s}", seed=1 + s)
            raw = [lv["value"] @ LUMA for lv in b.levels]
            den = denoise_bake(b)
            err_raw.append(ref.error_of(raw, range(len(raw))))
            err_den.append(ref.error_of(den, range(len(den))))
            if raw_sum is None:
                raw_sum, den_sum = [r.copy() for r in raw], [d.copy() for d in den]
                raw_sq, den_sq = [r**2 for r in raw], [d**2 for d in den]
            else:
                for k in range(len(raw)):
                    raw_sum[k] += raw[k]
                    den_sum[k] += den[k]
                    raw_sq[k] += raw[k] ** 2
                    den_sq[k] += den[k] ** 2

        def mean_se(total, sq):
            m = [t / SEEDS for t in total]
            return m, [np.maximum(q / SEEDS - mm**2, 0) / (SEEDS - 1) for q, mm in zip(sq, m, strict=True)]

        rm, rse = mean_se(raw_sum, raw_sq)
        dm, dse = mean_se(den_sum, den_sq)
        rows.append(
            {
                "spp": spp,
                "error_raw": float(np.mean(err_raw)),
                "error_denoised": float(np.mean(err_den)),
                "bias_raw": bias_stats(ref, rm, rse),
                "bias_denoised": bias_stats(ref, dm, dse),
            }
        )
    return {"zone": zone_name, "tod": tod, "rows": rows}


def sunlit_plane(worker, work: Path, quick: bool) -> dict:
    """A 40 km ground plane of albedo 0.6 under a 1000 W/m^2 sun at 30 degrees: A = 150 W/m^2."""
    work.mkdir(parents=True, exist_ok=True)
    (work / "plane.mtl").write_text("newmtl ground\nKd 0.6 0.6 0.6\n")
    obj = work / "plane.obj"
    obj.write_text(
        "mtllib plane.mtl\nusemtl ground\nv -20000 0 -20000\nv 20000 0 -20000\nv 20000 0 20000\n"
        "v -20000 0 20000\nf 1 3 2\nf 1 4 3\n"
    )
    zb = {
        "name": "plane",
        "bounds": {"x0": -32, "z0": -32, "x1": 32, "z1": 32},
        "resolution": 64,
        "levels": [1.0, 3.0, 6.0],
        "geometry": [{"path": str(obj)}],
    }
    el = math.radians(30)
    lighting = {
        "sun": {"direction": [0.0, math.sin(el), -math.cos(el)], "irradiance": [1000.0] * 3, "angular_radius": 0.0},
        "sky": {"type": "constant", "radiance": [0, 0, 0]},
        "point_lights": [],
        "spot_lights": [],
    }
    OVERHEAD["seconds"] = 0.0
    b = bake_subzone(worker, zb, lighting, 16 if quick else 64, {}, work, "plane")
    expected = 0.6 * 1000 * math.sin(el) / 2
    raw = np.concatenate([(lv["value"] @ LUMA).ravel() for lv in b.levels])
    den = np.concatenate([d.ravel() for d in denoise_bake(b)])
    return {
        "expected": expected,
        "raw": float(raw.mean()),
        "denoised": float(den.mean()),
        "raw_rms": float(np.sqrt(((raw / expected - 1) ** 2).mean())),
        "denoised_rms": float(np.sqrt(((den / expected - 1) ** 2).mean())),
    }


def report(results: list[dict], plane: dict, minutes: float, load: tuple) -> str:
    lines = [
        "## Denoiser",
        "",
        f"`python -m bakefarm_tools.bench.denoise` ({minutes:.1f} min, {os.cpu_count()} cores, load average "
        f"{load[0]:.1f} / {load[1]:.1f}); the filter: bakefarm_tools.denoise (joint bilateral, range kernel "
        f"from each texel's standard error, radius 2). Bias from the mean of {SEEDS} seeds against the reference.",
        "",
        "| case | spp | error raw | error denoised | bias of the sum raw / denoised | per-texel bias raw / denoised |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        for row in r["rows"]:
            br, bd = row["bias_raw"], row["bias_denoised"]
            lines.append(
                f"| {r['zone']} {r['tod']} | {row['spp']} | {100 * row['error_raw']:.1f} % | "
                f"{100 * row['error_denoised']:.1f} % | {100 * br['sum']:+.2f} % / {100 * bd['sum']:+.2f} % | "
                f"{100 * br['texel']:.1f} % / {100 * bd['texel']:.1f} % |"
            )
    lines += [
        "",
        f"Sunlit plane (A = {plane['expected']:.1f}): raw mean {plane['raw']:.3f} (texel rms "
        f"{100 * plane['raw_rms']:.2f} %), denoised {plane['denoised']:.3f} "
        f"({100 * plane['denoised_rms']:.2f} %).",
    ]
    return "\n".join(lines) + "\n"


def run(workdir: Path, cases=CASES, quick: bool = False) -> str:
    start, load0 = time.perf_counter(), os.getloadavg()[0]
    worker = find_worker()
    create_examples(workdir / "assets")
    results = [run_case(worker, workdir / "assets" / "zones", z, t, workdir, quick) for z, t in cases]
    plane = sunlit_plane(worker, workdir, quick)
    return report(results, plane, (time.perf_counter() - start) / 60, (load0, os.getloadavg()[0]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bakefarm_tools.bench.denoise",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--cases", help="comma-separated zone-tod")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    cases = CASES if not args.cases else tuple(tuple(c.split("-", 1)) for c in args.cases.split(","))
    with tempfile.TemporaryDirectory(prefix="bakefarm-denoise-") as work:
        print(run(Path(work), cases, args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
