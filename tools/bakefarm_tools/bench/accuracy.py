"""Speed against accuracy (``make bench-accuracy``): for each example zone and Delft, a report in
docs/results/ (Markdown + PNG charts) of error against wall time for the estimators and sampler
variants, Mitsuba on the same points and cores, convergence slopes, what each simplification
costs and saves, memory against error (mip-packed slices vs a uniform 3D grid of the same bytes),
and the stability cases.

Everything runs on a *sub-zone*: a 64 m x 64 m square at the zone's centre with 1 m texels at
level 0 (resolution 64) and the zone's first seven slice heights (64^2 ... 1^2 texels), lit by
the zone's lighting and seeing the zone's whole geometry. All seven levels go through one
``bakefarm-worker bake --jobs`` run, as in a real bake, so the radiance cache is shared across
levels as it is across the jobs of a zone. Errors are against a path-traced reference of the same
texels (2048 samples per texel, its own variance subtracted): the per-texel relative RMS error
sqrt(mean(((A - A_ref)^2 - se_ref^2) / max(A_ref, 0.05 mean A_ref)^2)) of the luminance over the
texels that are in free space. Time is CPU time (user + system, all threads) of the worker run with
2 threads, the least of the repeats, less the CPU time of the same run at 1 sample per texel
(process start, scene load, tile files); ray counts alongside. CPU time, not wall time, because
the benchmark machine's 2 cores are shared with other work: on an idle machine wall time is CPU
time / 2 (both threads busy), and CPU time is what a farm pays for.

    python -m bakefarm_tools.bench.accuracy [--zones harbour,oldtown,...] [--out docs/results] [--quick] [--final-only]
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bakefarm.bake import find_worker, repo_root
from bakefarm.estimators import FINAL_SAMPLES  # the most samples of "final" (a zone's default), used by the report
from bakefarm.plan import JOB_SCHEMA
from bakefarm.slices import fill_invalid, read_exr
from bakefarm.zones import load_lighting, load_zone

from ..examples import create_examples

NAME = "accuracy"
LUMA = np.array([0.2126, 0.7152, 0.0722])
THREADS = 2

#: (zone, time of day): every zone by day, Delft at dawn (low sun), and one night (local lights,
#: emissive signs found only by chance hits: the hard case).
ZONES = (("harbour", "noon"), ("oldtown", "noon"), ("downtown", "noon"), ("delft", "dawn"), ("harbour", "night"))

SUB_SIZE = 64.0      # metres a side
SUB_RES = 64         # level-0 texels a side (1 m)
SUB_LEVELS = 7       # 64^2 .. 1^2
REF_SPP = 2048
REF_SEED = 1000003
SPP = (16, 32, 64, 128, 256, 512, 1024)
TARGETS = (0.2, 0.1, 0.05, 0.03, 0.02)  # adaptive: target relative standard error per texel
ADAPT_MAX = 1024
ADAPT_MIN = 16
ESTIMATORS = {
    "path": {},
    "path-random": {"sampler": "random"},
    # emitters and envmap skies found by chance hits only (no next-event estimation of them)
    "path-no-nee": {"sample_emitters": False},
    "cache": {"estimator": "cache", "cache_samples": 4},
    "cache-16": {"estimator": "cache", "cache_samples": 16},
}
ADAPTIVE = {
    "path+adaptive": {},
    "cache+adaptive": {"estimator": "cache", "cache_samples": 4},
}


# --------------------------------------------------------------------------- baking the sub-zone


@dataclass
class Bake:
    levels: list[dict]   # per level: value (H, W, 3), valid, n, var (H, W, 3)
    seconds: float       # sampling time: worker wall time less OVERHEAD
    rays: int


#: Seconds of a worker run that do not depend on the samples (process start, scene load, tile
#: files), measured per zone as the same run at 1 sample per texel; subtracted from every time.
OVERHEAD = {"seconds": 0.0}


def cpu_children() -> float:
    """CPU seconds (user + system) of finished child processes so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def subzone(zone) -> dict:
    b = zone.bounds
    cx, cz = (b.x0 + b.x1) / 2, (b.z0 + b.z1) / 2
    h = SUB_SIZE / 2
    return {"name": f"{zone.name}-sub", "bounds": {"x0": cx - h, "z0": cz - h, "x1": cx + h, "z1": cz + h},
            "resolution": SUB_RES, "levels": [float(x) for x in zone.levels[:SUB_LEVELS]],
            "geometry": [{"path": str(g.path), "sha256": g.sha256} for g in zone.geometry]}


def bake_subzone(worker, zone_block: dict, lighting: dict, samples: int, settings: dict, work: Path,
                 tag: str, repeats: int = 1, levels=None, seed: int = 1, level_settings=None) -> Bake:
    """``level_settings(k)``: settings of level k on top of ``settings`` (per-level targets)."""
    work.mkdir(parents=True, exist_ok=True)
    tag = "".join(c if c.isalnum() or c in "-_." else "_" for c in tag)
    levels = range(len(zone_block["levels"])) if levels is None else levels
    jobs = []
    for k in levels:
        size = zone_block["resolution"] >> k
        jobs.append({"schema": JOB_SCHEMA, "job_id": f"{tag}-L{k}", "zone": zone_block, "lighting": lighting,
                     "product": "irradiance", "level": k, "tile": {"x": 0, "y": 0, "width": size, "height": size},
                     "samples": int(samples), "seed": int(seed),
                     "settings": {"max_bounces": 64, "include_direct": False, "ao_radius": 10.0, **settings,
                                  **(level_settings(k) if level_settings else {})}})
    jp = work / f"{tag}.jsonl"
    jp.write_text("".join(json.dumps(j) + "\n" for j in jobs))
    out = work / tag
    times, rays = [], 0
    for _ in range(repeats):
        start = cpu_children()
        res = subprocess.run([str(worker), "bake", "--jobs", str(jp), "--out-dir", str(out), "--threads", str(THREADS)],
                             check=True, capture_output=True, text=True)
        times.append(cpu_children() - start)
        rays = sum(json.loads(line)["rays"] for line in res.stdout.splitlines() if '"event":"done"' in line)
    result = []
    for j in jobs:
        ch, _, _ = read_exr(out / f"{j['job_id']}.exr")
        result.append({"value": np.stack([ch["R"], ch["G"], ch["B"]], -1).astype(np.float64),
                       "valid": ch["valid"].astype(np.float64), "n": ch["n"].astype(np.float64),
                       "var": np.stack([ch["var.R"], ch["var.G"], ch["var.B"]], -1).astype(np.float64),
                       "se": np.stack([ch["se.R"], ch["se.G"], ch["se.B"]], -1).astype(np.float64)})
    return Bake(result, max(float(np.min(times)) - OVERHEAD["seconds"], 1e-3), rays)


def bake_layers(worker, zb: dict, heights, g: int, lighting: dict, samples: int, work: Path, tag: str) -> Bake:
    """A g x g slice over the sub-zone per height, all in one worker run: each is a g x g tile of
    the level 0 of a zone of power-of-two resolution widened so that its texels are size / g."""
    work.mkdir(parents=True, exist_ok=True)
    b = zb["bounds"]
    res = 1 << (g - 1).bit_length()
    width = (b["x1"] - b["x0"]) / g * res
    bounds = {"x0": b["x0"], "z0": b["z0"], "x1": b["x0"] + width, "z1": b["z0"] + width}
    jobs = []
    for i, h in enumerate(heights):
        z = dict(zb, resolution=res, levels=[float(h)], bounds=bounds, name=f"{zb['name']}-{tag}-{i}")
        jobs.append({"schema": JOB_SCHEMA, "job_id": f"{tag}-{i}", "zone": z, "lighting": lighting,
                     "product": "irradiance", "level": 0, "tile": {"x": 0, "y": 0, "width": g, "height": g},
                     "samples": int(samples), "seed": 1,
                     "settings": {"max_bounces": 64, "include_direct": False, "ao_radius": 10.0}})
    jp = work / f"{tag}.jsonl"
    jp.write_text("".join(json.dumps(j) + "\n" for j in jobs))
    start = time.perf_counter()
    subprocess.run([str(worker), "bake", "--jobs", str(jp), "--out-dir", str(work / tag), "--threads", str(THREADS)],
                   check=True, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    levels = []
    for j in jobs:
        ch, _, _ = read_exr(work / tag / f"{j['job_id']}.exr")
        levels.append({"value": np.stack([ch["R"], ch["G"], ch["B"]], -1).astype(np.float64),
                       "valid": ch["valid"].astype(np.float64), "n": ch["n"].astype(np.float64),
                       "var": np.stack([ch["var.R"], ch["var.G"], ch["var.B"]], -1).astype(np.float64)})
    return Bake(levels, seconds, 0)


def _lum(x):
    return np.asarray(x) @ LUMA


class Reference:
    """The reference bake and the masks/weights of the error metric."""

    def __init__(self, ref: Bake):
        self.ref = ref
        self.lum, self.se2, self.mask, self.scale = [], [], [], []
        all_lum = np.concatenate([_lum(lv["value"])[lv["valid"] >= 0.5] for lv in ref.levels])
        floor = 0.05 * float(all_lum.mean()) if all_lum.size else 1.0
        for lv in ref.levels:
            lum = _lum(lv["value"])
            self.lum.append(lum)
            self.se2.append((lv["var"] @ LUMA**2) / np.maximum(lv["n"], 1))
            self.mask.append(lv["valid"] >= 0.5)
            self.scale.append(np.maximum(lum, floor))

    def error(self, bake: Bake, levels=None) -> float:
        num, cnt = 0.0, 0
        for k, lv in enumerate(bake.levels):
            if levels is not None and k not in levels:
                continue
            m = self.mask[k]
            d2 = (_lum(lv["value"]) - self.lum[k]) ** 2 - self.se2[k]
            num += float((d2 / self.scale[k] ** 2)[m].sum())
            cnt += int(m.sum())
        return math.sqrt(max(num, 0.0) / max(cnt, 1))

    def error_of(self, values: list[np.ndarray], levels) -> float:
        num, cnt = 0.0, 0
        for k in levels:
            m = self.mask[k]
            d2 = (values[k] - self.lum[k]) ** 2 - self.se2[k]
            num += float((d2 / self.scale[k] ** 2)[m].sum())
            cnt += int(m.sum())
        return math.sqrt(max(num, 0.0) / max(cnt, 1))


def time_at_error(curve: list[tuple[float, float]], target: float) -> float | None:
    """Time at which a (time, error) curve reaches ``target``: a straight line fitted to
    log error against log time over the curve's points, used within half to twice the errors the
    curve spans (None outside)."""
    pts = [(t, e) for t, e in curve if t > 0 and e > 0]
    if len(pts) < 2:
        return None
    lt, le = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    if not (np.exp(le.min()) / 2 <= target <= np.exp(le.max()) * 2):
        return None
    b, a = np.polyfit(lt, le, 1)
    if b >= 0:
        return None
    return float(math.exp((math.log(target) - a) / b))


def slope(xs, ys) -> float:
    x, y = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    ok = np.isfinite(y)
    return float(np.polyfit(x[ok], y[ok], 1)[0]) if ok.sum() >= 2 else float("nan")


# --------------------------------------------------------------------------- memory vs error


def _bilinear(img: np.ndarray, x0, z0, size_m, xs, zs) -> np.ndarray:
    n = img.shape[0]
    fx = np.clip((xs - x0) / size_m * n - 0.5, 0, n - 1)
    fz = np.clip((zs - z0) / size_m * n - 0.5, 0, n - 1)
    i0, j0 = np.floor(fx).astype(int), np.floor(fz).astype(int)
    i1, j1 = np.minimum(i0 + 1, n - 1), np.minimum(j0 + 1, n - 1)
    tx, tz = fx - i0, fz - j0
    return ((img[j0, i0] * (1 - tx) + img[j0, i1] * tx) * (1 - tz) + (img[j1, i0] * (1 - tx) + img[j1, i1] * tx) * tz)


def _layered(layers: list[np.ndarray], heights, x0, z0, size_m, pts) -> np.ndarray:
    """Bilinear in each layer, linear between the layers that bracket y (clamped)."""
    h = np.asarray(heights, float)
    samples = np.stack([_bilinear(L, x0, z0, size_m, pts[:, 0], pts[:, 2]) for L in layers], axis=0)
    lod = np.interp(pts[:, 1], h, np.arange(len(h)))
    k0 = np.floor(lod).astype(int)
    k1 = np.minimum(k0 + 1, len(h) - 1)
    t = lod - k0
    idx = np.arange(len(pts))
    return samples[k0, idx] * (1 - t) + samples[k1, idx] * t


def _filled_lum(bake: Bake) -> list[np.ndarray]:
    out = []
    for lv in bake.levels:
        f = fill_invalid(lv["value"].astype(np.float32), lv["valid"].astype(np.float32), 0.05)
        out.append(_lum(f.values.astype(np.float64)))
    return out


# --------------------------------------------------------------------------- one zone


def run_zone(worker, assets: Path, zone_name: str, tod: str, work: Path, out_dir: Path, quick: bool) -> dict:
    from ..reference.agreement import exact_lighting
    from ..reference.mitsuba_ref import MitsubaReference, mitsuba_available
    from ..reference.points import baker_points

    zone = load_zone(assets / zone_name)
    lighting = load_lighting(zone, tod).to_job()
    zb = subzone(zone)
    work = work / f"{zone_name}-{tod}"
    spp_list = SPP[:4] if quick else SPP
    ref_spp = 512 if quick else REF_SPP
    t0 = time.perf_counter()
    OVERHEAD["seconds"] = 0.0
    OVERHEAD["seconds"] = bake_subzone(worker, zb, lighting, 1, {}, work, "overhead", repeats=3).seconds
    # The reference has its own seed: the same seed would share its first samples with every run.
    ref = Reference(bake_subzone(worker, zb, lighting, ref_spp, {}, work, "ref", seed=REF_SEED))
    report: dict = {"zone": zone_name, "tod": tod, "subzone": zb["bounds"], "ref_spp": ref_spp,
                    "overhead": OVERHEAD["seconds"],
                    "ref_seconds": ref.ref.seconds, "curves": {}, "rays": {}}

    # Error vs time: estimators over samples per texel, adaptive over targets.
    curves: dict[str, list] = {}
    by_spp: dict[str, list] = {}
    for name, settings in ESTIMATORS.items():
        for spp in spp_list:
            b = bake_subzone(worker, zb, lighting, spp, settings, work, f"{name}-{spp}", repeats=1)
            e = ref.error(b)
            curves.setdefault(name, []).append((b.seconds, e))
            by_spp.setdefault(name, []).append((spp, e))
            report["rays"].setdefault(name, []).append((spp, b.rays))
    for name, settings in ADAPTIVE.items():
        for target in (TARGETS[:3] if quick else TARGETS):
            b = bake_subzone(worker, zb, lighting, ADAPT_MAX,
                             {**settings, "target_rel_error": target, "min_samples": ADAPT_MIN}, work,
                             f"{name}-{target}", repeats=1)
            curves.setdefault(name, []).append((b.seconds, ref.error(b)))
    # The new "final" default (bakefarm.estimators) at the final sample count, against path tracing.
    from bakefarm.estimators import quality_settings

    final = quality_settings("final", lighting)
    fb = bake_subzone(worker, zb, lighting, FINAL_SAMPLES, final, work, "final", repeats=1,
                      level_settings=lambda k: quality_settings("final", lighting, k))
    pb = bake_subzone(worker, zb, lighting, FINAL_SAMPLES, {}, work, "final-path", repeats=1)
    fe = ref.error(fb)
    tp = time_at_error(curves["path"], fe)
    report["final"] = {"settings": final, "error": fe, "seconds": fb.seconds, "rays": fb.rays,
                       "path_error": ref.error(pb), "path_seconds": pb.seconds, "path_rays": pb.rays,
                       "speedup": (tp / fb.seconds) if tp else None}
    curves["final default"] = [(fb.seconds, fe)]
    report["curves"] = curves
    report["convergence"] = {k: {"points": v, "slope": slope([p[0] for p in v if p[0] >= 16],
                                                             [p[1] for p in v if p[0] >= 16])}
                             for k, v in by_spp.items()}
    # Who reaches an error first: time ratios against plain path tracing, at fixed errors and at
    # the errors plain path tracing reaches with 256 and 1024 samples.
    ratios = {}
    path_err = dict(by_spp["path"])
    targets = [0.2, 0.1, 0.05, 0.03] + [path_err[k] for k in (256, 1024) if k in path_err]
    for target in targets:
        tp = time_at_error(curves["path"], target)
        row = {}
        for name, c in curves.items():
            tx = time_at_error(c, target)
            row[name] = (tp / tx) if (tp and tx) else None
        ratios[target] = row
    report["speedup_vs_path"] = ratios

    # Mitsuba on the same points and cores.
    if mitsuba_available():
        rng = np.random.default_rng(5)
        b0 = zb["bounds"]
        cand = np.column_stack([rng.uniform(b0["x0"], b0["x1"], 400), rng.uniform(1.0, 16.0, 400),
                                rng.uniform(b0["z0"], b0["z1"], 400)])
        exact = exact_lighting(lighting)
        job = {"schema": JOB_SCHEMA, "job_id": f"{zone_name}-pts", "zone": zb, "lighting": exact,
               "product": "irradiance", "level": 0, "tile": {"x": 0, "y": 0, "width": 1, "height": 1},
               "samples": 64, "seed": 1, "settings": {"max_bounces": 64, "include_direct": False, "ao_radius": 10.0}}
        pref = baker_points(worker, dict(job, seed=REF_SEED), cand, 4096 if quick else 16384, work,
                            threads=THREADS, tag="pref")
        keep = pref["valid"] >= 0.999
        pts = cand[keep][:256]
        ref_l = _lum(pref["mean"][keep][:256])
        ref_se2 = ((pref["stderr"][keep][:256]) ** 2) @ LUMA**2
        floor = 0.05 * ref_l.mean()

        def perr(mean):
            d2 = (_lum(mean) - ref_l) ** 2 - ref_se2
            return math.sqrt(max(float((d2 / np.maximum(ref_l, floor) ** 2).mean()), 0.0))

        mi = MitsubaReference(job, work / "mitsuba")
        mi.estimate(pts[:8], 16, seed=1)  # compile the kernels once
        pcurves: dict[str, list] = {}
        pspp = (16, 64, 256) if quick else (16, 64, 256, 1024)
        for spp in pspp:
            for name, st in (("baker path", {}), ("baker cache", {"estimator": "cache", "cache_samples": 4})):
                j = dict(job, settings={**job["settings"], **st})
                r = baker_points(worker, j, pts, spp, work, threads=THREADS, tag=f"p-{spp}")
                pcurves.setdefault(name, []).append((r["cpu_seconds"], perr(r["mean"])))
            r = mi.estimate(pts, spp, seed=spp)
            pcurves.setdefault("mitsuba path", []).append((r["cpu"], perr(r["mean"])))
        report["points_curves"] = pcurves
        pr = {}
        mi_err = [e for _, e in pcurves["mitsuba path"]]
        for target in (0.2, 0.1, 0.05, mi_err[-1]):
            tm = time_at_error(pcurves["mitsuba path"], target)
            pr[target] = {n: ((tm / t) if (tm and (t := time_at_error(c, target))) else None)
                          for n, c in pcurves.items() if n != "mitsuba path"}
        report["speedup_vs_mitsuba"] = pr
        report["points"] = len(pts)

    # Simplifications: error against the reference and time saved, at 256 samples (path).
    base_spp = 64 if quick else 256
    base = bake_subzone(worker, zb, lighting, base_spp, {}, work, "simp-base", repeats=1)
    simp = []
    for label, st in [("1 bounce", {"max_bounces": 1}), ("2 bounces", {"max_bounces": 2}),
                      ("4 bounces", {"max_bounces": 4}), ("8 bounces", {"max_bounces": 8}),
                      ("centre samples (no area averaging)", {"area_average": False}),
                      ("skip emissive surfaces", {"skip_emissive": True})]:
        b = bake_subzone(worker, zb, lighting, base_spp, st, work, f"simp-{label.split()[0]}-{len(simp)}",
                         repeats=1)
        simp.append((label, ref.error(b), 1 - b.seconds / base.seconds, b.seconds, 1 - b.rays / base.rays))
    # Lower-resolution upper slices: levels >= 3 at half resolution (box down, bilinear up).
    up = [k for k in range(3, SUB_LEVELS)]
    half = [_lum(lv["value"]) for lv in ref.ref.levels]
    for k in up:
        img = half[k]
        if img.shape[0] >= 2:
            small = img.reshape(img.shape[0] // 2, 2, img.shape[1] // 2, 2).mean(axis=(1, 3))
            n = img.shape[0]
            c = (np.arange(n) + 0.5) / n * SUB_SIZE
            X, Z = np.meshgrid(c, c)
            half[k] = _bilinear(small, 0.0, 0.0, SUB_SIZE, X.ravel(), Z.ravel()).reshape(n, n)
    texels_all = sum((SUB_RES >> k) ** 2 for k in range(SUB_LEVELS))
    texels_saved = sum(0.75 * (SUB_RES >> k) ** 2 for k in up)
    simp.append(("upper slices (L3+) at half resolution", ref.error_of(half, up) if up else 0.0,
                 texels_saved / texels_all, None, texels_saved / texels_all))
    simp.append(("  (base: the same slices at full resolution)", ref.error(base, up), 0.0, None, 0.0))
    report["simplifications"] = {"base_error": ref.error(base), "base_seconds": base.seconds, "spp": base_spp,
                                 "rows": simp}
    if mitsuba_available() and "points" in report:
        report["textured"] = textured_albedo(job, pts, work, quick)

    # Memory vs error: the mip-packed slices against uniform 3D grids of the same texel count.
    report["memory"] = memory_vs_error(worker, zb, lighting, ref, work, quick)
    report["minutes"] = (time.perf_counter() - t0) / 60
    from .accuracy_report import write_zone_report

    write_zone_report(report, out_dir)
    return report


def textured_albedo(job: dict, pts: np.ndarray, work: Path, quick: bool) -> dict:
    """The baker keeps one mean albedo per material. The example zones have no textures, so the
    cost of that is measured in Mitsuba: every material gets a 1 m checkerboard of 0.5x and 1.5x its
    albedo (the same mean), against the plain mean albedo, at the same points."""
    from ..reference.mitsuba_ref import MitsubaReference

    spp = 256 if quick else 1024
    plain = MitsubaReference(job, work / "mi-plain").estimate(pts, spp, seed=11)
    tex = MitsubaReference(job, work / "mi-tex", checker=1.0).estimate(pts, spp, seed=12)
    lp, lt = _lum(plain["mean"]), _lum(tex["mean"])
    se2 = (plain["stderr"] ** 2) @ LUMA**2 + (tex["stderr"] ** 2) @ LUMA**2
    floor = 0.05 * lt.mean()
    err = math.sqrt(max(float((((lp - lt) ** 2 - se2) / np.maximum(lt, floor) ** 2).mean()), 0.0))
    return {"error": err, "bias": float(lp.sum() / lt.sum() - 1), "spp": spp}


def memory_vs_error(worker, zb: dict, lighting: dict, ref: Reference, work: Path, quick: bool) -> dict:
    from ..reference.points import baker_points

    heights = zb["levels"]
    b = zb["bounds"]
    size_m = b["x1"] - b["x0"]
    texels = sum((SUB_RES >> k) ** 2 for k in range(len(heights)))
    rng = np.random.default_rng(9)
    n = 600 if quick else 1500
    # Half the queries anywhere in the volume, half near the ground (1..6 m) where players are.
    ys = np.concatenate([rng.uniform(heights[0], heights[-1], n // 2), rng.uniform(heights[0], 6.0, n - n // 2)])
    q = np.column_stack([rng.uniform(b["x0"], b["x1"], n), ys, rng.uniform(b["z0"], b["z1"], n)])
    near = np.arange(n) >= n // 2
    job = {"schema": JOB_SCHEMA, "job_id": "mem", "zone": zb, "lighting": lighting, "product": "irradiance",
           "level": 0, "tile": {"x": 0, "y": 0, "width": 1, "height": 1}, "samples": 64, "seed": 3,
           "settings": {"max_bounces": 64, "include_direct": False, "ao_radius": 10.0}}
    truth_spp = 1024 if quick else 4096
    pr = baker_points(worker, job, q, truth_spp, work, threads=THREADS, tag="mem")
    ok = pr["valid"] >= 0.999
    q, truth, near = q[ok], _lum(pr["mean"][ok]), near[ok]
    se2 = ((pr["stderr"][ok]) ** 2) @ LUMA**2
    floor = 0.05 * truth.mean()

    def err(pred):
        e2 = (((pred - truth) ** 2) - se2) / np.maximum(truth, floor) ** 2
        return {"all": math.sqrt(max(float(e2[~near].mean()), 0.0)),
                "near": math.sqrt(max(float(e2[near].mean()), 0.0))}

    mip = _filled_lum(ref.ref)
    rows = [{"layout": f"mip-packed: {len(heights)} slices {SUB_RES}^2..{SUB_RES >> (len(heights) - 1)}^2 "
                       f"at {', '.join(f'{h:g}' for h in heights)} m", "texels": texels,
             "error": err(_layered(mip, heights, b["x0"], b["z0"], size_m, q))}]
    for ny in (3, 5, 7):
        g = int(math.floor(math.sqrt(texels / ny)))
        hs = [float(h) for h in np.linspace(heights[0], heights[-1], ny)]
        # g x g texels of size_m / g: a g x g tile of a power-of-two level whose zone is widened.
        layers_bake = bake_layers(worker, zb, hs, g, lighting, 256 if quick else 1024, work, f"grid{ny}")
        layers = _filled_lum(layers_bake)
        rows.append({"layout": f"uniform grid {g}x{g}x{ny} at {', '.join(f'{h:.1f}' for h in hs)} m",
                     "texels": g * g * ny, "error": err(_layered(layers, hs, b["x0"], b["z0"], size_m, q))})
    noise = {"all": math.sqrt(float((se2[~near] / np.maximum(truth[~near], floor) ** 2).mean())),
             "near": math.sqrt(float((se2[near] / np.maximum(truth[near], floor) ** 2).mean()))}
    return {"queries": int(ok.sum()), "rows": rows, "truth_spp": truth_spp, "noise": noise}


def run(workdir: Path, zones=ZONES, out_dir: Path | None = None, quick: bool = False) -> str:
    """The bench convention: Markdown for docs/results.md (the summary)."""
    from ..reference import stability

    start = time.perf_counter()
    worker = find_worker()
    out_dir = out_dir or repo_root() / "docs" / "results"
    create_examples(workdir / "assets")
    reports = []
    for zone, tod in zones:
        print(f"-- {zone} ({tod})", flush=True)
        reports.append(run_zone(worker, workdir / "assets" / "zones", zone, tod, workdir, out_dir, quick))
        print(f"   done in {reports[-1]['minutes']:.1f} min", flush=True)
    rows = stability.run_all(worker, workdir / "stability")
    from .accuracy_report import write_summary

    path = write_summary(reports, rows, out_dir, (time.perf_counter() - start) / 60)
    # Next-event estimation of emitters and envmap skies against chance hits (its own report).
    from . import light_sampling

    light_sampling.run(workdir / "light-sampling", out_dir=out_dir, quick=quick)
    # The final quality's candidates, per-texel error against CPU time (its own report).
    from . import accuracy_final

    accuracy_final.run(workdir / "final", zones, out_dir=out_dir, quick=quick)
    with path.open("a") as f:
        f.write("\nLight sampling (next-event estimation of emitters and envmap skies against chance hits, "
                "noon, dawn, night and an HDR sky): [accuracy-light-sampling.md](accuracy-light-sampling.md).\n"
                "\nThe final quality's default from the chart of its candidates (per-texel error against CPU "
                "time, issue 13): [accuracy-final.md](accuracy-final.md).\n")
    return path.read_text()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.accuracy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--zones", help="comma-separated zone names (default: all four)")
    p.add_argument("--out", type=Path, help="report folder (default: docs/results)")
    p.add_argument("--quick", action="store_true", help="fewer samples (a smoke run, not for the record)")
    p.add_argument("--final-only", action="store_true",
                   help="only the final quality's chart (bakefarm_tools.bench.accuracy_final)")
    args = p.parse_args(argv)
    zones = ZONES
    if args.zones:
        want = args.zones.split(",")
        zones = tuple(z for z in ZONES if z[0] in want)
    with tempfile.TemporaryDirectory(prefix="bakefarm-accuracy-") as work:
        if args.final_only:
            from . import accuracy_final

            print(accuracy_final.run(Path(work), zones, args.out, args.quick))
            return 0
        print(run(Path(work), zones, args.out, args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
