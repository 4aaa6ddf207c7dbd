"""The slice denoisers measured: the joint bilateral filter (bakefarm_tools.denoise) and Open Image
Denoise (bakefarm_tools.denoise_oidn) in its variants, on the accuracy benchmark's sub-zone of an
example zone (64 m, 7 levels, 64^2..1^2 texels) at noon, a low sun (dawn, 8 degrees) and night, and
on the Mitsuba agreement scenes (oldtown noon, delft dawn, harbour night, the Cornell box: the
baker agrees with Mitsuba there, so what the denoiser moves from the baker's converged reference is
what it adds), and on analytic planes.

Per case and samples per texel, over ``SEEDS`` independent bakes, for the raw bake and each method,
all on the luminance of the free-space texels of every level:

- error: the relative RMS error per texel against a 2048-sample reference of another seed, its own
  noise subtracted (as bench/accuracy.py);
- sum: the relative bias of the summed luminance against the reference;
- signed: the mean over texels of the signed relative difference (x - ref) / scale against the
  reference, and its standard error over the seeds;
- texel: the RMS per-texel relative bias of the mean over the seeds against the reference, the
  seeds' and the reference's noise subtracted (the measure of the bilateral filter's first
  section; the raw column is its floor);
- added: the RMS per-texel relative bias the denoiser adds, from the paired difference
  mean_s(D(x_s) - x_s) (its seed noise subtracted): the raw bake is unbiased, so this is the
  denoiser's own bias, and it is far less noisy than against the reference.

scale = max(ref, 0.05 mean ref). The analytic planes (an infinite plane of albedo 0.6, lit by a
sun at 30 degrees, A = rho E sin(el) / 2, or by a constant sky of radiance L, A = pi L (1 + rho) / 2,
at every height) give the bias of the mean against the exact value with its standard error.

    python -m bakefarm_tools.bench.denoise [--cases harbour-noon,...] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bakefarm.bake import find_worker
from bakefarm.plan import JOB_SCHEMA
from bakefarm.slices import read_exr
from bakefarm.zones import load_lighting, load_zone

from ..denoise import LUMA, denoise_level
from ..denoise_oidn import OidnSettings, denoise_level_oidn
from ..examples import create_examples
from ..reference.agreement import CORNELL
from .accuracy import REF_SEED, REF_SPP, THREADS, Bake, Reference, subzone

NAME = "denoise"
#: (zone, time of day): noon, low sun, night, and the agreement scenes; "cornell" is the Cornell box
CASES = (("harbour", "noon"), ("delft", "dawn"), ("harbour", "night"), ("oldtown", "noon"), ("cornell", ""))
SPP = (16, 64, 256)
SEEDS = 4
FEATURE_SPP = 64  # AO and height bakes that make the OIDN aux images
RAW = {"target": 0.0, "keep_sum": False}  # OIDN's output alone: no blend, no level sum kept
DEFAULT = "oidn geometry aux clean blend 2 % sum kept (default)"
METHODS = {
    "bilateral": None,
    "oidn ao aux": OidnSettings(filter_type="RT", aux="ao", clean_aux=False, **RAW),
    "oidn geometry aux clean": OidnSettings(filter_type="RT", aux="geometry", clean_aux=True, **RAW),
    "oidn no aux": OidnSettings(filter_type="RT", aux="none", **RAW),
    "oidn lightmap": OidnSettings(filter_type="RTLightmap", **RAW),
    "oidn lightmap all levels": OidnSettings(filter_type="RTLightmap", min_size=1, **RAW),
    "oidn lightmap blend 2 % sum kept": OidnSettings(filter_type="RTLightmap"),
    "oidn lightmap blend 5 % sum kept": OidnSettings(filter_type="RTLightmap", target=0.05),
    DEFAULT: OidnSettings(),
}
#: the rows of the summary table
SUMMARY = ("bilateral", "oidn lightmap blend 2 % sum kept", DEFAULT)


def bake_levels(worker, zb: dict, lighting: dict, product: str, samples: int, work: Path, tag: str, seed: int = 1):
    """Every level of the zone block ``zb`` as one worker run (height: level 0 only, as the worker
    bakes it); per level a dict of its channels."""
    work.mkdir(parents=True, exist_ok=True)
    jobs = []
    for k in range(1 if product == "height" else len(zb["levels"])):
        size = zb["resolution"] >> k
        jobs.append(
            {
                "schema": JOB_SCHEMA,
                "job_id": f"{tag}-L{k}",
                "zone": zb,
                "lighting": lighting,
                "product": product,
                "level": k,
                "tile": {"x": 0, "y": 0, "width": size, "height": size},
                "samples": int(samples),
                "seed": int(seed),
                "settings": {"max_bounces": 64, "include_direct": False, "ao_radius": 10.0},
            }
        )
    jp = work / f"{tag}.jsonl"
    jp.write_text("".join(json.dumps(j) + "\n" for j in jobs))
    subprocess.run(
        [str(worker), "bake", "--jobs", str(jp), "--out-dir", str(work / tag), "--threads", str(THREADS)],
        check=True,
        capture_output=True,
        text=True,
    )
    out = []
    for j in jobs:
        ch, _, _ = read_exr(work / tag / f"{j['job_id']}.exr")
        lv = {k: v.astype(np.float64) for k, v in ch.items()}
        if product == "irradiance":
            lv["value"] = np.stack([lv["R"], lv["G"], lv["B"]], -1)
            lv["var"] = np.stack([lv["var.R"], lv["var.G"], lv["var.B"]], -1)
            lv["se"] = np.stack([lv["se.R"], lv["se.G"], lv["se.B"]], -1)
        out.append(lv)
    return out


def features(worker, zb: dict, lighting: dict, work: Path) -> list[dict]:
    """Per level: ao (H, W), height (H, W), the level height and texel size."""
    ao = bake_levels(worker, zb, lighting, "ao", FEATURE_SPP, work, "ao")
    h0 = bake_levels(worker, zb, lighting, "height", FEATURE_SPP, work, "height")[0]["Y"]
    hm = []
    for k in range(len(ao)):  # level k's texel is 2^k level-0 texels a side: its highest geometry is their max
        f = 1 << k
        hm.append({"Y": h0.reshape(h0.shape[0] // f, f, h0.shape[1] // f, f).max(axis=(1, 3))})
    b = zb["bounds"]
    return [
        {
            "ao": a["Y"],
            "height": h["Y"],
            "level_height": float(zb["levels"][k]),
            "texel_m": (b["x1"] - b["x0"]) / (zb["resolution"] >> k),
        }
        for k, (a, h) in enumerate(zip(ao, hm, strict=True))
    ]


def denoise_all(levels: list[dict], feats: list[dict]) -> dict[str, list[np.ndarray]]:
    """Luminance per level of the raw bake and of each method."""
    out = {"raw": [lv["value"] @ LUMA for lv in levels]}
    for name, s in METHODS.items():
        res = []
        for lv, f in zip(levels, feats, strict=True):
            if s is None:
                se2 = lv["se"] ** 2 @ LUMA**2
                res.append(denoise_level(lv["value"], lv["valid"], se2) @ LUMA)
            else:
                res.append(
                    denoise_level_oidn(
                        lv["value"], lv["valid"], lv["se"], f["ao"], f["height"], f["level_height"], f["texel_m"], s
                    )
                    @ LUMA
                )
        out[name] = res
    return out


def _flat(ref: Reference, lums: list[np.ndarray]) -> np.ndarray:
    return np.concatenate([lum[ref.mask[k]] for k, lum in enumerate(lums)])


def stats(ref: Reference, runs: list[dict[str, list[np.ndarray]]]) -> dict:
    """The figures of the module doc per method, from the seeds' luminances ``runs``."""
    lref, scale = _flat(ref, ref.lum), _flat(ref, ref.scale)
    rse2 = _flat(ref, ref.se2)
    s_n = len(runs)
    raw = np.stack([_flat(ref, r["raw"]) for r in runs])
    out = {}
    for name in runs[0]:
        x = np.stack([_flat(ref, r[name]) for r in runs])
        m = x.mean(0)
        se2 = x.var(0, ddof=1) / s_n
        signed = ((x - lref) / scale).mean(1)
        texel = np.mean(((m - lref) ** 2 - se2 - rse2) / scale**2)
        d = x - raw
        dm, dse2 = d.mean(0), d.var(0, ddof=1) / s_n
        added = np.mean((dm**2 - dse2) / scale**2)
        err = [math.sqrt(max(np.mean(((xi - lref) ** 2 - rse2) / scale**2), 0.0)) for xi in x]
        out[name] = {
            "error": float(np.mean(err)),
            "sum": float((m - lref).sum() / lref.sum()),
            "signed": float(signed.mean()),
            "signed_se": float(signed.std(ddof=1) / math.sqrt(s_n)),
            "texel": math.sqrt(max(float(texel), 0.0)),
            "added": math.sqrt(max(float(added), 0.0)),
            "added_signed": float((dm / scale).mean()),
            "added_sum": float(dm.sum() / lref.sum()),
        }
    return out


def cornell_block() -> tuple[dict, dict]:
    zb = {
        "name": "cornell",
        "bounds": {"x0": -1.0, "z0": -1.0, "x1": 1.0, "z1": 1.0},
        "resolution": 64,
        "levels": [0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75],
        "geometry": [{"path": str(CORNELL)}],
    }
    return zb, {"sky": {"type": "constant", "radiance": [0, 0, 0]}, "point_lights": [], "spot_lights": []}


def run_case(worker, zones: Path, zone_name: str, tod: str, work: Path, quick: bool) -> dict:
    if zone_name == "cornell":
        zb, lighting = cornell_block()
    else:
        zone = load_zone(zones / zone_name)
        lighting, zb = load_lighting(zone, tod).to_job(), subzone(zone)
    work = work / f"{zone_name}-{tod}"
    ref_levels = bake_levels(worker, zb, lighting, "irradiance", 512 if quick else REF_SPP, work, "ref", REF_SEED)
    ref = Reference(Bake(ref_levels, 0.0, 0))
    feats = features(worker, zb, lighting, work)
    rows = []
    for spp in SPP[:2] if quick else SPP:
        runs = [
            denoise_all(bake_levels(worker, zb, lighting, "irradiance", spp, work, f"s{spp}-{s}", 1 + s), feats)
            for s in range(SEEDS)
        ]
        rows.append({"spp": spp, "stats": stats(ref, runs)})
    return {"zone": zone_name, "tod": tod or "emissive", "rows": rows}


#: the analytic planes: name -> what lights them
PLANES = ("sun", "constant sky", "gradient sky")


def plane_scene(work: Path, kind: str, resolution: int = 64, levels=(1.0, 3.0, 6.0)) -> tuple[dict, dict, float]:
    """A 40 km plane of albedo rho = 0.6 at y = 0 and what lights it (``kind``, one of PLANES): the
    zone block, the lighting and the exact A of every texel at every height.

    - sun: 1000 W/m^2 at 30 degrees, black sky: A = rho E sin(el) / 2;
    - constant sky of radiance L = 10: A = pi L (1 + rho) / 2;
    - gradient sky, horizon h = 2 to zenith z = 30, linear in sin(elevation) mu: for uniform sphere
      directions mu is uniform, so the sky half gives (h + z) / 4; the plane's radiance is rho E / pi
      with E = 2 pi (h / 2 + (z - h) / 3); A = pi ((h + z) / 4 + rho (h + 2 (z - h) / 3) / 2).
    The first two are exact under the baker's stratification (each sample sees one of two constant
    radiances, stated error 0); the gradient sky has noise (11 % per texel at 16 samples)."""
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
        "resolution": resolution,
        "levels": [float(h) for h in levels],
        "geometry": [{"path": str(obj)}],
    }
    rho, dark = 0.6, {"point_lights": [], "spot_lights": []}
    if kind == "constant sky":
        return zb, {"sky": {"type": "constant", "radiance": [10.0] * 3}, **dark}, math.pi * 10.0 * (1 + rho) / 2
    if kind == "gradient sky":
        h, z = 2.0, 30.0
        sky = {"type": "gradient", "zenith": [z] * 3, "horizon": [h] * 3, "ground": [0.0] * 3}
        return zb, {"sky": sky, **dark}, math.pi * ((h + z) / 4 + rho * (h + 2 * (z - h) / 3) / 2)
    if kind != "sun":
        raise ValueError(f"plane {kind!r}: one of {PLANES}")
    el = math.radians(30)
    sun = {"direction": [0.0, math.sin(el), -math.cos(el)], "irradiance": [1000.0] * 3, "angular_radius": 0.0}
    return zb, {"sun": sun, "sky": {"type": "constant", "radiance": [0, 0, 0]}, **dark}, rho * 1000 * math.sin(el) / 2


def plane(worker, work: Path, kind: str, quick: bool) -> dict:
    """Every method on an analytic plane (plane_scene): the bias of the mean with its standard error
    over the seeds, and the RMS per-texel relative difference from the exact value."""
    zb, lighting, expected = plane_scene(work, kind)
    tag = kind.replace(" ", "-")
    feats = features(worker, zb, lighting, work / tag)
    runs = [
        denoise_all(
            bake_levels(worker, zb, lighting, "irradiance", 16 if quick else 64, work / tag, f"p{s}", 1 + s), feats
        )
        for s in range(SEEDS)
    ]
    out = {"expected": expected, "name": kind}
    for name in runs[0]:
        per_seed = np.array([np.concatenate([x.ravel() for x in r[name]]).mean() / expected - 1 for r in runs])
        rms = np.mean(
            [np.sqrt(np.mean((np.concatenate([x.ravel() for x in r[name]]) / expected - 1) ** 2)) for r in runs]
        )
        out[name] = {
            "bias": float(per_seed.mean()),
            "se": float(per_seed.std(ddof=1) / math.sqrt(SEEDS)),
            "rms": float(rms),
        }
    return out


def _pct(x, signed=False):
    return f"{100 * x:+.2f} %" if signed else f"{100 * x:.2f} %"


def report(results: list[dict], planes: list[dict], minutes: float, load: tuple) -> str:
    names = ["raw", *METHODS]
    lines = [
        "## Denoiser",
        "",
        f"`python -m bakefarm_tools.bench.denoise` ({minutes:.1f} min, {os.cpu_count()} cores, load average "
        f"{load[0]:.1f} / {load[1]:.1f}); {SEEDS} seeds per row; figures over the free-space texels of all levels.",
        "",
        "Summary: error raw -> denoised; the bias the denoiser adds to the sum, and per texel (RMS, paired).",
        "",
        "| case | spp | raw error | " + " | ".join(f"{n}: error, sum, per texel" for n in SUMMARY) + " |",
        "|---|---|---|" + "---|" * len(SUMMARY),
    ]
    for r in results:
        for row in r["rows"]:
            st = row["stats"]
            cells = [
                f"{_pct(st[n]['error'])}, {_pct(st[n]['added_sum'], True)}, {_pct(st[n]['added'])}" for n in SUMMARY
            ]
            lines.append(
                f"| {r['zone']} {r['tod']} | {row['spp']} | {_pct(st['raw']['error'])} | " + " | ".join(cells) + " |"
            )
    lines += [
        "",
        "| case | spp | method | error | sum | signed +- se | texel | added | added signed |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        for row in r["rows"]:
            for n in names:
                s = row["stats"][n]
                lines.append(
                    f"| {r['zone']} {r['tod']} | {row['spp']} | {n} | {_pct(s['error'])} | {_pct(s['sum'], True)} | "
                    f"{_pct(s['signed'], True)} +- {_pct(s['signed_se'])} | {_pct(s['texel'])} | "
                    f"{_pct(s['added'])} | {_pct(s['added_signed'], True)} |"
                )
    lines += ["", "| plane | method | bias of the mean +- se | texel rms |", "|---|---|---|---|"]
    for p in planes:
        for n in names:
            lines.append(
                f"| {p['name']} (A = {p['expected']:.2f}) | {n} | {100 * p[n]['bias']:+.3f} % +- "
                f"{100 * p[n]['se']:.3f} % | {_pct(p[n]['rms'])} |"
            )
    return "\n".join(lines) + "\n"


def run(workdir: Path, cases=CASES, quick: bool = False) -> str:
    start, load0 = time.perf_counter(), os.getloadavg()[0]
    worker = find_worker()
    create_examples(workdir / "assets")
    results = []
    for z, t in cases:
        results.append(run_case(worker, workdir / "assets" / "zones", z, t, workdir, quick))
        print(report(results, [], (time.perf_counter() - start) / 60, (load0, os.getloadavg()[0])), file=sys.stderr)
    planes = [plane(worker, workdir / "plane", kind, quick) for kind in PLANES]
    return report(results, planes, (time.perf_counter() - start) / 60, (load0, os.getloadavg()[0]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bakefarm_tools.bench.denoise",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--cases", help="comma-separated zone-tod (cornell for the Cornell box)")
    p.add_argument("--quick", action="store_true")
    args = p.parse_args(argv)
    cases = CASES if not args.cases else tuple((tuple(c.split("-", 1)) + ("",))[:2] for c in args.cases.split(","))
    with tempfile.TemporaryDirectory(prefix="bakefarm-denoise-") as work:
        print(run(Path(work), cases, args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
