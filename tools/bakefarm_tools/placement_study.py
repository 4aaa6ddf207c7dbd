"""Level placement study and memory comparison (docs/results.md, "Level placement" and "Memory").

    python -m bakefarm_tools.placement_study [--examples DIR] [--out DIR] [--zones a,b] [--samples N]
                                       [--window TEXELS] [--heights N] [--tod noon] [--threads N]

For each example zone (written by ``bakefarm examples create`` into a temporary folder unless
``--examples`` is given), at the zone's own resolution (512 for the examples):

1. Sub-regions: four ``--window`` x ``--window`` (32) texel squares of level 0, one centred in
   each quadrant of the zone (an unbiased sample, neither its busiest nor its emptiest part).
2. A dense reference: ``--heights`` (64) slices at jittered, stratified heights spread
   uniformly over the volume the texture serves, [ground, ground + max(120 m, 1.25 x tallest)],
   each at full level-0 resolution over the sub-regions, baked by bakefarm-worker with
   ``--samples`` samples per texel (noon).  A second bake of every 8th slice with other seeds
   gives the noise floor: the median relative difference of two independent bakes of a texel.
3. Each schedule -- fixed (the original technique: 1, 3, 6, 10, 16, 25, 40, 70, 120 m), uniform
   (N heights evenly from 1 m to 120 m), auto (``bakefarm.placement``) -- baked as the real
   texture would be (level k at R / 2^k texels over the whole zone; only the texels the
   sub-regions' lookups touch, plus a margin, are baked), filled like a real bake and read with
   the runtime sampler (``bakefarm.sampler``).
4. Error: at every reference texel that is entirely in free space (valid fraction 1), the
   trilinear lookup at the texel centre and height against the reference texel: relative error
   of the luminance |L - L_ref| / L_ref; median and 95th percentile, also by height band.

Memory at equal error: a uniform 3D grid built from the reference (free-space means of b x b
level-0 texels, every s-th reference slice as a layer, trilinear, evaluated at the held-out
slices) and a per-surface lightmap (the coarsest texel size whose rebuild of the slices within
3 m of the ground reaches the error; bytes = surface area / texel^2 x 8 B x 1.3 chart padding).
The errors are compared after taking out noise in quadrature (see docs/results.md), and a real
preview bake of the zone with the auto levels gives the EXR and KTX2 file sizes.

Results go to ``OUT/placement.json`` and ``OUT/placement.md``; reference bakes are cached in
OUT/<zone>/ (delete to re-bake).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bakefarm.bake import find_worker, run_worker
from bakefarm.placement import PlacementModel, auto_levels, height_field, read_triangles
from bakefarm.sampler import ZoneTexture
from bakefarm.slices import read_exr, resample
from bakefarm.zones import load_lighting, load_zone

FIXED = [1.0, 3.0, 6.0, 10.0, 16.0, 25.0, 40.0, 70.0, 120.0]
LUMA = np.array([0.2126, 0.7152, 0.0722])


def uniform_schedule(n: int) -> list[float]:
    return [float(x) for x in np.round(np.linspace(FIXED[0], FIXED[-1], n), 3)]


def choose_windows(zone, size: int) -> list[tuple[int, int]]:
    """Level-0 texel origins of the size x size sub-regions: one centred in each quadrant of the
    zone (an unbiased sample of the zone, not its most or least busy part)."""
    R = zone.resolution
    q = R // 4
    return [(max(0, min(R - size, cx - size // 2)), max(0, min(R - size, cy - size // 2)))
            for cy in (q, 3 * q) for cx in (q, 3 * q)]


def _job(zone, lighting, job_id: str, levels, level: int, tile, samples: int, seed: int):
    zb = zone.job_zone()
    zb["levels"] = [float(h) for h in levels]
    return {
        "schema": "bakefarm.job/1", "job_id": job_id, "zone": zb, "lighting": lighting.to_job(),
        "product": "irradiance", "level": level,
        "tile": {"x": tile[0], "y": tile[1], "width": tile[2], "height": tile[3]},
        "samples": samples, "seed": seed, "settings": zone.bake.to_job(),
    }


def _bake(worker, jobs, work: Path, threads) -> dict[str, dict]:
    work.mkdir(parents=True, exist_ok=True)
    jp = work / "jobs.jsonl"
    jp.write_text("".join(json.dumps(j, sort_keys=True) + "\n" for j in jobs))
    run_worker(worker, jp, work, jobs, threads)
    return {j["job_id"]: read_exr(work / f"{j['job_id']}.exr")[0] for j in jobs}


def reference(zone, lighting, worker, windows, size, heights, samples, work: Path, threads,
              seed_offset: int = 1000, tag: str = "ref"):
    """(values (W, K, s, s, 3), valid (W, K, s, s)) of the dense reference, cached in work/."""
    cache = work / f"{tag}.npz"
    key = json.dumps({"windows": windows, "size": size, "heights": heights, "samples": samples,
                      "zone": zone.name, "geometry": zone.geometry_hash(), "tod": lighting.name,
                      "seed_offset": seed_offset})
    if cache.is_file():
        d = np.load(cache, allow_pickle=False)
        if str(d["key"]) == key:
            return d["values"], d["valid"]
    jobs = [_job(zone, lighting, f"{tag}-w{w}-{i:02d}", [h], 0, (wx, wy, size, size), samples,
                 zone.bake.seed + seed_offset + i)
            for w, (wx, wy) in enumerate(windows) for i, h in enumerate(heights)]
    res = _bake(worker, jobs, work / f"{tag}-tiles", threads)
    vals = np.zeros((len(windows), len(heights), size, size, 3), np.float32)
    valid = np.zeros((len(windows), len(heights), size, size), np.float32)
    for w in range(len(windows)):
        for i in range(len(heights)):
            c = res[f"{tag}-w{w}-{i:02d}"]
            vals[w, i] = np.stack([c["R"], c["G"], c["B"]], axis=2)
            valid[w, i] = c["valid"]
    np.savez_compressed(cache, key=key, values=vals, valid=valid)
    return vals, valid


def texture_levels(zone, lighting, worker, schedule, windows, size, samples, work: Path, threads, tag="s"):
    """The levels of a texture with the given heights (level k at resolution >> k texels over
    the whole zone, as baked for real).  Only the texels the windows' lookups touch, plus a
    margin, are baked; each crop is filled like a real level."""
    from bakefarm.slices import fill_invalid

    R = zone.resolution
    cache = work / "levels.npz"
    key = json.dumps({"schedule": list(schedule), "windows": windows, "size": size, "samples": samples,
                      "zone": zone.name, "geometry": zone.geometry_hash(), "tod": lighting.name})
    if cache.is_file():
        d = np.load(cache, allow_pickle=False)
        if str(d["key"]) == key:
            return [d[f"L{k}"] for k in range(len(schedule))]
    jobs, crops = [], []
    for k in range(len(schedule)):
        s = max(1, R >> k)
        f = R / s
        boxes = []
        for wx, wy in windows:
            x0 = max(0, int(math.floor(wx / f)) - 2)
            y0 = max(0, int(math.floor(wy / f)) - 2)
            x1 = min(s, int(math.ceil((wx + size) / f)) + 2)
            y1 = min(s, int(math.ceil((wy + size) / f)) + 2)
            if (x1 - x0) * (y1 - y0) * 2 >= s * s:  # most of the level: bake it whole
                boxes = [(0, 0, s, s)]
                break
            boxes.append((x0, y0, x1 - x0, y1 - y0))
        for b, box in enumerate(boxes):
            crops.append((k, s, box))
            jobs.append(_job(zone, lighting, f"{tag}-L{k}-c{b}", schedule, k, box, samples, zone.bake.seed))
    res = _bake(worker, jobs, work, threads)
    levels = [np.zeros((max(1, R >> k),) * 2 + (3,), np.float32) for k in range(len(schedule))]
    has = [False] * len(schedule)
    for j, (k, _s, (x0, y0, w, h)) in zip(jobs, crops, strict=True):
        c = res[j["job_id"]]
        fr = fill_invalid(np.stack([c["R"], c["G"], c["B"]], axis=2), c["valid"], zone.bake.min_valid_fraction)
        levels[k][y0:y0 + h, x0:x0 + w] = fr.values
        has[k] = has[k] or not fr.empty
    good = [k for k, ok in enumerate(has) if ok]
    for k, ok in enumerate(has):  # a level entirely inside geometry: the nearest level's values
        if not ok and good:
            src = min(good, key=lambda j: (abs(j - k), j))
            levels[k] = resample(levels[src], levels[k].shape[0])
    np.savez_compressed(cache, key=key, **{f"L{k}": lv for k, lv in enumerate(levels)})
    return levels


def _window_points(zone, window, size):
    b = zone.bounds
    R = zone.resolution
    t0x, t0z = (b.x1 - b.x0) / R, (b.z1 - b.z0) / R
    iy, ix = np.mgrid[0:size, 0:size]
    return b.x0 + (window[0] + ix + 0.5) * t0x, b.z0 + (window[1] + iy + 0.5) * t0z


def evaluate(levels, schedule, zone, windows, size, ref_vals, ref_valid, heights, use=None):
    """Relative luminance errors of the trilinear lookup at the free reference texels; also
    returns each point's height.  ``use`` (K,) bool selects reference heights."""
    tex = ZoneTexture(levels, {"levels": list(schedule), "num_levels": len(schedule),
                               "bounds": zone.bounds.to_job()}, ["R", "G", "B"])
    errs, ys = [], []
    for w, window in enumerate(windows):
        xs, zs = _window_points(zone, window, size)
        for j, h in enumerate(heights):
            if use is not None and not use[j]:
                continue
            ok = ref_valid[w, j] >= 0.999
            Lr = ref_vals[w, j] @ LUMA
            ok &= Lr > 0
            if not ok.any():
                continue
            v, _ = tex.sample(np.c_[xs[ok], np.full(ok.sum(), h), zs[ok]])
            errs.append(np.abs(v @ LUMA - Lr[ok]) / Lr[ok])
            ys.append(np.full(ok.sum(), h))
    return np.concatenate(errs), np.concatenate(ys)


def _stats(e):
    return {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "n": int(e.size)}


def _box(v, valid, box, mvf):
    """Free-space box means of one slice (s, s, 3) over box x box texels, filled."""
    from bakefarm.slices import fill_invalid

    s = v.shape[0] // box
    w = (valid >= mvf).astype(np.float64)
    ws = w.reshape(s, box, s, box).sum(axis=(1, 3))
    vs = (v.astype(np.float64) * w[..., None]).reshape(s, box, s, box, 3).sum(axis=(1, 3))
    mean = np.where(ws[..., None] > 0, vs / np.maximum(ws, 1e-9)[..., None], 0.0)
    return fill_invalid(mean, ws / (box * box), 1e-9).values


BANDS = ((0, 3), (3, 10), (10, 25), (25, 50), (50, 1e9))


def band_medians(e, ys, ground) -> dict[str, float]:
    out = {}
    for a, c in BANDS:
        sel = (ys - ground >= a) & (ys - ground < c)
        if sel.any():
            out[f"{a}-{c if c < 1e9 else 'top'}"] = float(np.median(e[sel]))
    return out


def grid_error(ref_vals, ref_valid, heights, zone, windows, size, box, stride, use=None, ground=0.0):
    """Median error of a uniform 3D grid built from the reference: horizontal cells of box x box
    level-0 texels (free-space means), every stride-th reference slice as a layer, trilinear
    lookup, evaluated at the other (held-out) slices (and within ``use``)."""
    K = len(heights)
    layers = list(range(0, K, stride))
    if layers[-1] != K - 1:
        layers.append(K - 1)
    held = np.ones(K, bool)
    held[layers] = False
    if use is not None:
        held &= use
    if len(layers) == 1:
        held = np.ones(K, bool) if use is None else use.copy()
    b, R = zone.bounds, zone.resolution
    t0x, t0z = (b.x1 - b.x0) / R, (b.z1 - b.z0) / R
    errs, yss = [], []
    for w, (wx, wy) in enumerate(windows):
        lv = [_box(ref_vals[w, j], ref_valid[w, j], box, zone.bake.min_valid_fraction) for j in layers]
        wb = replace(b, x0=b.x0 + wx * t0x, x1=b.x0 + (wx + size) * t0x,
                     z0=b.z0 + wy * t0z, z1=b.z0 + (wy + size) * t0z)
        wz = replace(zone, bounds=wb, resolution=size)
        e, ys = evaluate(lv, [heights[j] for j in layers], wz, [(0, 0)], size, ref_vals[w:w + 1],
                         ref_valid[w:w + 1], heights, use=held)
        errs.append(e)
        yss.append(ys)
    e, ys = np.concatenate(errs), np.concatenate(yss)
    return float(np.median(e)), band_medians(e, ys, ground)


def _slice_error(ref_vals, ref_valid, use, box, zone) -> float:
    """Median error of each reference slice in ``use`` rebuilt from box x box free-space means
    (read back bilinearly): the horizontal-resolution error of a surface texel of that size."""
    from bakefarm.sampler import bilinear

    errs = []
    W, K, s = ref_vals.shape[:3]
    iy, ix = np.mgrid[0:s, 0:s]
    u, v = (ix + 0.5) / s, (iy + 0.5) / s
    for w in range(W):
        for j in range(K):
            if not use[j]:
                continue
            ok = ref_valid[w, j] >= 0.999
            Lr = ref_vals[w, j] @ LUMA
            ok &= Lr > 0
            if not ok.any():
                continue
            rec = bilinear(_box(ref_vals[w, j], ref_valid[w, j], box, zone.bake.min_valid_fraction),
                           u[ok], v[ok]) @ LUMA
            errs.append(np.abs(rec - Lr[ok]) / Lr[ok])
    return float(np.median(np.concatenate(errs))) if errs else float("nan")


def surface_area(zone) -> float:
    t = read_triangles([f.path for f in zone.geometry]).triangles
    b = zone.bounds
    c = t.mean(axis=1)
    inside = (c[:, 0] >= b.x0) & (c[:, 0] <= b.x1) & (c[:, 2] >= b.z0) & (c[:, 2] <= b.z1)
    t = t[inside]
    return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())


def file_sizes(zone, tod, levels, work: Path, worker, threads) -> dict:
    """Bake the irradiance of the zone with the given levels at preview quality, assemble it
    and export KTX2: the bytes of irradiance.exr and irradiance.ktx2 for one time of day."""
    import shutil

    from bakefarm.bake import bake
    from bakefarm.texture import export_ktx2

    done = work / "sizes.json"
    key = {"levels": list(levels), "geometry": zone.geometry_hash(), "tod": tod}
    if done.is_file():
        d = json.loads(done.read_text())
        if d.get("key") == key:
            return d["sizes"]
    zdir = work / "zone" / zone.name
    if zdir.exists():
        shutil.rmtree(zdir)
    shutil.copytree(zone.root, zdir)
    text = (zdir / "zone.toml").read_text()
    import re

    text = re.sub(r"(?m)^levels = .*$", "levels = [" + ", ".join(f"{h:g}" for h in levels) + "]", text)
    (zdir / "zone.toml").write_text(text)
    res = bake(zdir, tod, work / "out", quality="preview", products=("irradiance",), threads=threads,
               worker=worker, progress=False)
    exr = res.textures["irradiance"]
    ktx = export_ktx2(exr, work / "out" / "irradiance.ktx2")
    sizes = {"exr_bytes": exr.stat().st_size, "ktx2_bytes": ktx.stat().st_size,
             "samples": res.manifest_data.get("samples")}
    done.write_text(json.dumps({"key": key, "sizes": sizes}))
    return sizes


def texture_bytes(R: int, channels: int = 4, bytes_per: int = 2) -> int:
    return sum(max(1, R >> k) ** 2 for k in range(R.bit_length())) * channels * bytes_per


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bakefarm_tools.placement_study", description=__doc__.split("\n")[0])
    ap.add_argument("--examples", type=Path, help="example asset repo (default: create one in a temp dir)")
    ap.add_argument("--out", type=Path, default=Path("out/placement-study"))
    ap.add_argument("--zones", default="harbour,oldtown,downtown,delft")
    ap.add_argument("--tod", default="noon")
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--window", type=int, default=32, help="texels a side of each of the 4 sub-regions")
    ap.add_argument("--heights", type=int, default=64)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--worker", default=None)
    ap.add_argument("--no-memory", action="store_true", help="skip the uniform grid / lightmap comparison")
    args = ap.parse_args(argv)
    worker = find_worker(args.worker)
    tmp = None
    if args.examples is None:
        from .examples import create_examples

        tmp = tempfile.TemporaryDirectory(prefix="bakefarm-examples-")
        args.examples = Path(tmp.name)
        create_examples(args.examples)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    results = {"settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
                            if k not in ("examples", "out", "worker", "threads")}, "zones": {}}
    t_start = time.time()
    for name in [z for z in args.zones.split(",") if z]:
        zone = load_zone(args.examples / "zones" / name)
        lighting = load_lighting(zone, args.tod)
        b = zone.bounds
        geom_files = [f.path for f in zone.geometry]
        t = time.time()
        auto = list(auto_levels(geom_files, (b.x0, b.z0, b.x1, b.z1), zone.resolution, len(FIXED)))
        t_auto = time.time() - t
        model = PlacementModel(height_field(read_triangles(geom_files), (b.x0, b.z0, b.x1, b.z1)),
                               (b.x0, b.z0, b.x1, b.z1), zone.resolution, candidates=8)
        windows = choose_windows(zone, args.window)
        rng = np.random.default_rng(12345)
        K = args.heights
        lo, hi = model.ground, model.top
        heights = [float(lo + (hi - lo) * (i + rng.uniform(0.02, 0.98)) / K) for i in range(K)]
        work = out / name
        print(f"[{name}] windows {windows} ({args.window} texels), ground {lo:.2f} m, tallest "
              f"{model.tallest:.1f} m, volume top {hi:.1f} m; auto levels {auto} ({t_auto:.1f} s)",
              file=sys.stderr)
        ref_vals, ref_valid = reference(zone, lighting, worker, windows, args.window, heights,
                                        args.samples, work, args.threads)
        # noise floor: an independent bake (other seeds) of every 8th reference slice
        sub = list(range(0, K, 8))
        r2_vals, r2_valid = reference(zone, lighting, worker, windows, args.window, [heights[i] for i in sub],
                                      args.samples, work, args.threads, seed_offset=5000, tag="ref2")
        fe = []
        for w in range(len(windows)):
            for a, i in enumerate(sub):
                ok = (ref_valid[w, i] >= 0.999) & (r2_valid[w, a] >= 0.999)
                L1, L2 = ref_vals[w, i][ok] @ LUMA, r2_vals[w, a][ok] @ LUMA
                good = L1 > 0
                fe.append(np.abs(L2[good] - L1[good]) / L1[good])
        floor = float(np.median(np.concatenate(fe)))
        zres = {"windows": windows, "ground": lo, "top": hi, "tallest": model.tallest,
                "noise_floor": floor, "schedules": {}}
        for sname, sched in (("fixed", FIXED), ("uniform", uniform_schedule(len(FIXED))), ("auto", auto)):
            levels = texture_levels(zone, lighting, worker, sched, windows, args.window, args.samples,
                                    work / f"{sname}-tiles", args.threads, tag=sname)
            e, ys = evaluate(levels, sched, zone, windows, args.window, ref_vals, ref_valid, heights)
            low = ys <= model.tallest
            bands = band_medians(e, ys, lo)
            zres["schedules"][sname] = {"levels": sched, **_stats(e), "below_tallest": _stats(e[low]),
                                        "bands": bands}
            print(f"[{name}] {sname:8s} median {np.median(e):.4f} p95 {np.percentile(e, 95):.4f} "
                  f"({e.size} points) levels {sched}\n    bands {bands}", file=sys.stderr)
        if not args.no_memory:
            # equal error at every height: the cheapest grid whose median error in each height
            # band is at most the auto texture's in that band (see docs/results.md)
            tex_bands = zres["schedules"]["auto"]["bands"]
            t0 = (b.x1 - b.x0) / zone.resolution
            dz = (hi - lo) / K
            opts = []
            for box in (1, 2, 4, 8):
                for stride in (2, 4, 8, 16, 32):
                    med, bands = grid_error(ref_vals, ref_valid, heights, zone, windows, args.window, box,
                                            stride, ground=lo)
                    sh, sv = t0 * box, dz * stride
                    nbytes = math.ceil((b.x1 - b.x0) / sh) * math.ceil((b.z1 - b.z0) / sh) * \
                        (math.ceil((hi - lo) / sv) + 1) * 8
                    worst = max(bands[k] / tex_bands[k] for k in bands if k in tex_bands)
                    opts.append({"texel_m": sh, "layer_m": sv, "median": med, "bands": bands,
                                 "worst_ratio": worst, "bytes": nbytes})
            ok = [o for o in opts if o["worst_ratio"] <= 1.0]
            grid = dict(min(ok, key=lambda o: o["bytes"]) if ok else min(opts, key=lambda o: o["worst_ratio"]))
            grid["meets_target"] = bool(ok)
            # lightmap: the coarsest texel whose rebuild of the slices within 3 m of the ground is
            # at most the texture's error there
            near = np.array([h <= lo + 3.0 for h in heights])
            target = tex_bands["0-3"]
            lm = None
            for box in (1, 2, 4, 8):
                err = _slice_error(ref_vals, ref_valid, near, box, zone)
                if lm is None or err <= target:
                    lm = {"texel_m": t0 * box, "median": err, "meets_target": err <= target}
            area = surface_area(zone)
            lm["surface_m2"] = area
            lm["bytes"] = int(area / lm["texel_m"] ** 2 * 8 * 1.3)
            R = zone.resolution
            zres["memory"] = {"target_median": zres["schedules"]["auto"]["median"], "target_bands": tex_bands,
                              "gpu_rgba16f": texture_bytes(R, 4, 2),
                              "uniform_grid": grid, "grid_options": opts, "lightmap": lm}
            # file sizes of a real bake of the zone with the auto levels (preview quality)
            try:
                zres["memory"]["files"] = file_sizes(zone, args.tod, auto, out / name / "bake", worker,
                                                     args.threads)
            except Exception as e:  # noqa: BLE001 - KTX2 needs node + ktx-parse
                print(f"[{name}] file sizes: {e}", file=sys.stderr)
        results["zones"][name] = zres
        (out / "placement.json").write_text(json.dumps(results, indent=2) + "\n")
    results["seconds"] = time.time() - t_start
    (out / "placement.json").write_text(json.dumps(results, indent=2) + "\n")
    md = render(results)
    (out / "placement.md").write_text(md)
    print(md)
    if tmp is not None:
        tmp.cleanup()
    return 0


def _mib(n) -> str:
    return "n/a" if n is None else f"{n / 2**20:.2f} MiB"


def render(results) -> str:
    lines = ["| zone | schedule | level heights (m) | median rel. error | p95 rel. error "
             "| median below the tallest roof | points |",
             "|---|---|---|---|---|---|---|"]
    for name, z in results["zones"].items():
        for sname, s in z["schedules"].items():
            lv = ", ".join(f"{h:g}" for h in s["levels"])
            lines.append(f"| {name} | {sname} | {lv} | {s['median']:.4f} | {s['p95']:.4f} | "
                         f"{s['below_tallest']['median']:.4f} | {s['n']} |")
    lines.append("")
    names = [f"{a}-{c if c < 1e9 else 'top'}" for a, c in BANDS]
    lines.append("| zone | schedule | " + " | ".join(f"median, {n} m above ground" for n in names) + " |")
    lines.append("|---|---|" + "---|" * len(names))
    for name, z in results["zones"].items():
        for sname, s in z["schedules"].items():
            lines.append(f"| {name} | {sname} | " + " | ".join(
                f"{s['bands'][n]:.4f}" if n in s.get("bands", {}) else "" for n in names) + " |")
    lines.append("")
    lines.append("| zone | ground (m) | tallest (m) | volume top (m) "
                 "| noise floor (median rel. difference of two reference bakes) |")
    lines.append("|---|---|---|---|---|")
    for name, z in results["zones"].items():
        lines.append(f"| {name} | {z['ground']:.2f} | {z['tallest']:.1f} | {z['top']:.1f} | {z['noise_floor']:.4f} |")
    if any("memory" in z for z in results["zones"].values()):
        lines.append("")
        lines.append("| zone | auto texture: median error (0-3 m) | mip-packed RGBA16F in memory "
                     "| irradiance.exr file (half, ZIP) | irradiance.ktx2 file "
                     "| uniform 3D grid RGBA16F at equal error in every height band (texel, layer spacing) "
                     "| per-surface lightmap RGBA16F at equal error within 3 m of the ground "
                     "(texel, surface area, median) |")
        lines.append("|---|---|---|---|---|---|---|")
        for name, z in results["zones"].items():
            m = z.get("memory")
            if not m:
                continue
            g, lightmap = m["uniform_grid"], m["lightmap"]
            lines.append(
                f"| {name} | {m['target_median']:.4f} ({m['target_bands']['0-3']:.4f}) | "
                f"{m['gpu_rgba16f'] / 2**20:.2f} MiB | "
                f"{_mib(m.get('files', {}).get('exr_bytes'))} | {_mib(m.get('files', {}).get('ktx2_bytes'))} | "
                f"{g['bytes'] / 2**20:.1f} MiB ({g['texel_m']:.2f} m, {g['layer_m']:.1f} m"
                f"{'' if g['meets_target'] else ', the best reachable'}) | "
                f"{lightmap['bytes'] / 2**20:.1f} MiB ({lightmap['texel_m']:.2f} m, "
                f"{lightmap['surface_m2'] / 1e3:.0f}k m^2, "
                f"{lightmap['median']:.4f}{'' if lightmap['meets_target'] else ', the best reachable'}) |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
