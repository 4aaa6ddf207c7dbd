"""Full-zone benchmark (issue 13's acceptance line): the example zones baked whole with the
project's own command, and their texels checked against a converged Mitsuba 3 reference.

For each zone and time of day:

1. ``bakefarm bake ZONE --tod TOD --quality final --threads 2`` (all products: irradiance, AO,
   height; the baker's defaults, unchanged), timed: wall time, and CPU time (user + system of the
   child processes). The machine's 2 cores may be shared, so CPU / 2 is also given: the wall time
   of an idle machine, where both threads are busy. The load average is printed beside it.
   The lighting is the zone's own with the two changes both renderers need to model it the same
   way (``reference.agreement.exact_lighting``): a delta sun (angular radius 0) and hard-edged
   spot lights (inner angle = outer angle), written as ``lighting/<tod>-exact.toml`` beside the
   zone's own file in the benchmark's copy of the examples.
2. A deterministic random subset of free-space irradiance texels (valid fraction >= 0.999),
   stratified by level (the same number from every level, or all of a level's free texels when it
   has fewer). Each level's texels also carry a weight (the level's free texels / texels drawn),
   so the headline figures are per texel of the zone, not per level.
3. A Mitsuba 3 reference of those texels: the texel's value as the baker defines it
   (docs/architecture.md, "What a texel holds"): A(p) area-averaged over the texel's footprint
   square at the level's height, each sample a uniform point of the square and a uniform
   direction, samples inside solid geometry (a back face first along w or -w) left out. Mitsuba
   estimates each sample by ``reference.mitsuba_ref.MitsubaReference`` (one ray per point).
   Samples come in rounds: 64, 192, 768, 3,072, 12,288 a texel (the nested prefixes 64 ... 16,384
   are Mitsuba's own error curve, step 5), then 32,768 more for every texel and then rounds of
   16,384 for texels whose relative standard error of the luminance is still above the target
   (``--ref-se``, 0.3 %), up to ``--ref-max`` samples, while the CPU budget (``--ref-cpu``) lasts.
4. The baker's error: per texel e = |L_baker - L_ref| / max(L_ref, 0.05 mean L_ref) of the
   luminance. The reference's own noise is taken out as in ``bench.accuracy`` (its variance is
   subtracted from the squared differences): the RMS is sqrt(sum(w (d^2 - se^2)/s^2) / sum w),
   and the median and p95 of e are multiplied by the same factor sqrt(1 - sum(w se^2/s^2) /
   sum(w d^2/s^2)) (exact when the reference's share of each texel's difference is the same for
   all texels; the raw figures are given too, an upper bound in expectation).
5. Mitsuba's speed at equal error: its error with the first n = 64 ... 16,384 samples of each
   texel, against a reference of the rest (independent samples), on a straight line of log error
   against log n; the n where the line reaches the baker's median (p95) error, times Mitsuba's CPU
   seconds per sample (all reference rounds), times the zone's irradiance texels, is Mitsuba's CPU
   time for the whole zone at the baker's error. The speed-up is that over the baker's CPU time
   for all three products (which is more than its irradiance alone: the ratio is a lower bound).

    python -m bakefarm_tools.bench.fullzone [--zones harbour,...] [--times noon,dawn,night]
        [--ref-texels 600] [--one-pass [noon,dawn,night]] [--out FILE.json] [--markdown FILE.md]

``--one-pass``: each zone's times of day (those of ``--times``, or the ones named) are also baked
together in one run, ``bakefarm bake ZONE --tod noon-exact,dawn-exact,... --quality final
--threads 2`` (paths shared, ao and height once: docs/results.md "All times of day of a zone in
one pass"), timed in the same run as the one-time bakes; its CPU and wall time over the number of
times is the cost per zone x time of day, and each time's textures are checked to be the bytes
of its one-time bake (so the one-time bake's error is the one-pass bake's).

Without ``--zones``/``--times``: every example zone at noon, Delft at dawn (8 degree sun) and
harbour at night, one case of each lighting first. With either, their cross product (default
zones: all four; times: noon).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NAME = "fullzone"
LUMA = np.array([0.2126, 0.7152, 0.0722])
THREADS = 2
ZONE_NAMES = ("harbour", "oldtown", "downtown", "delft")
#: One case of each lighting first, then the other zones at noon.
CASES = (
    ("harbour", "noon"),
    ("delft", "dawn"),
    ("harbour", "night"),
    ("oldtown", "noon"),
    ("downtown", "noon"),
    ("delft", "noon"),
)
FREE = 0.999  # a texel is in free space when its valid fraction is at least this
FLOOR = 0.05  # relative error denominators are at least FLOOR x the mean reference luminance
CURVE_ROUNDS = (64, 192, 768, 3072, 12288)  # nested prefixes 64, 256, 1024, 4096, 16384
BASE_REF = 32768  # samples every texel gets after the curve prefixes (the curve's reference)
ROUND = 16384  # later rounds, only for texels above the target standard error
BATCH = 1 << 20  # Mitsuba rays per call
SEED = 20261224


# --------------------------------------------------------------------------- statistics


def lum(rgb) -> np.ndarray:
    return np.asarray(rgb, dtype=np.float64) @ LUMA


def weighted_quantile(x, q: float, w=None) -> float:
    """The q-quantile of x with weights w (the inverse of the weighted empirical distribution,
    interpolated between midpoints of each sample's weight; plain np.quantile's 'hazen' rule for
    equal weights)."""
    x = np.asarray(x, dtype=np.float64)
    w = np.ones_like(x) if w is None else np.asarray(w, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    x, w = x[order], w[order]
    cum = (np.cumsum(w) - 0.5 * w) / w.sum()
    return float(np.interp(q, cum, x))


def texel_errors(value, ref, ref_se2, weights=None, floor: float = FLOOR) -> dict:
    """Per-texel relative error of ``value`` (luminance) against ``ref`` whose own variance is
    ``ref_se2``: median, p95 and RMS with the reference's noise taken out (module docstring, step
    4), and the raw median and p95."""
    value, ref, se2 = (np.asarray(a, dtype=np.float64) for a in (value, ref, ref_se2))
    w = np.ones_like(ref) if weights is None else np.asarray(weights, dtype=np.float64)
    scale = np.maximum(ref, floor * float(np.average(ref, weights=w)))
    d2 = (value - ref) ** 2 / scale**2
    s2 = se2 / scale**2
    total = float((w * d2).sum())
    noise = float((w * s2).sum())
    factor = math.sqrt(max(1.0 - noise / total, 0.0)) if total > 0 else 0.0
    e = np.sqrt(d2)
    raw_median, raw_p95 = weighted_quantile(e, 0.5, w), weighted_quantile(e, 0.95, w)
    return {
        "median": raw_median * factor,
        "p95": raw_p95 * factor,
        "rms": math.sqrt(max(total - noise, 0.0) / float(w.sum())),
        "raw_median": raw_median,
        "raw_p95": raw_p95,
        "factor": factor,
        "ref_se_median": weighted_quantile(np.sqrt(s2), 0.5, w),
        "texels": int(len(ref)),
    }


def bootstrap_interval(value, ref, ref_se2, weights, strata, draws: int = 400, seed: int = SEED) -> dict:
    """95 % intervals of the median and p95 of ``texel_errors``: texels drawn again with
    replacement within each stratum (level), so each level keeps its count and weight."""
    value, ref, se2, w, strata = (np.asarray(a) for a in (value, ref, ref_se2, weights, strata))
    rng = np.random.default_rng(seed)
    groups = [np.flatnonzero(strata == k) for k in np.unique(strata)]
    med, p95 = [], []
    for _ in range(draws):
        i = np.concatenate([rng.choice(g, size=len(g)) for g in groups])
        e = texel_errors(value[i], ref[i], se2[i], w[i])
        med.append(e["median"])
        p95.append(e["p95"])
    return {"median": np.quantile(med, [0.025, 0.975]).tolist(), "p95": np.quantile(p95, [0.025, 0.975]).tolist()}


def samples_at_error(ns, errors, target: float) -> dict:
    """Where a straight line through log error against log samples reaches ``target``:
    ``{"n", "slope", "extrapolated"}`` (n None when the line does not fall)."""
    pts = [(n, e) for n, e in zip(ns, errors, strict=True) if n > 0 and e > 0]
    if len(pts) < 2 or not target > 0:
        return {"n": None, "slope": None, "extrapolated": None}
    ln, le = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    b, a = np.polyfit(ln, le, 1)
    if b >= 0:
        return {"n": None, "slope": float(b), "extrapolated": None}
    n = math.exp((math.log(target) - a) / b)
    return {"n": n, "slope": float(b), "extrapolated": not (min(p[0] for p in pts) <= n <= max(p[0] for p in pts))}


class TexelSums:
    """Per texel sums of valid samples' RGB, their luminance squared, and counts, over a set of
    rounds (so that a prefix of the rounds can be compared with the rest)."""

    def __init__(self, texels: int):
        self.sum = np.zeros((texels, 3))
        self.sq = np.zeros(texels)
        self.n = np.zeros(texels)
        self.taken = np.zeros(texels)

    def add(self, idx: np.ndarray, values: np.ndarray, valid: np.ndarray) -> None:
        k = len(self.n)
        ok = valid.astype(np.float64)
        for c in range(3):
            self.sum[:, c] += np.bincount(idx, weights=values[:, c] * ok, minlength=k)
        self.sq += np.bincount(idx, weights=lum(values) ** 2 * ok, minlength=k)
        self.n += np.bincount(idx, weights=ok, minlength=k)
        self.taken += np.bincount(idx, minlength=k)

    def merged(self, other: TexelSums) -> TexelSums:
        out = TexelSums(len(self.n))
        for f in ("sum", "sq", "n", "taken"):
            setattr(out, f, getattr(self, f) + getattr(other, f))
        return out

    def mean_lum(self) -> np.ndarray:
        return lum(self.sum / np.maximum(self.n, 1)[:, None])

    def se2(self) -> np.ndarray:
        """The variance of the mean luminance (sample variance / n)."""
        n = np.maximum(self.n, 1)
        m = self.mean_lum()
        var = np.maximum(self.sq - n * m**2, 0.0) / np.maximum(self.n - 1, 1)
        return var / n


# --------------------------------------------------------------------------- the zone's texels


def exact_tod(zone_dir: Path, tod: str) -> str:
    """Write ``lighting/<tod>-exact.toml``: the zone's lighting with a delta sun and hard-edged
    spot lights (what Mitsuba models identically; ``reference.agreement.exact_lighting``)."""
    src = zone_dir / "lighting" / f"{tod}.toml"
    lines, outer = [], None
    for line in src.read_text().splitlines():
        if m := re.match(r"\s*outer_angle\s*=\s*(\S+)", line):
            outer = m.group(1)
        if re.match(r"\s*angular_radius\s*=", line):
            line = "angular_radius = 0.0"
        elif re.match(r"\s*inner_angle\s*=", line) and outer is not None:
            line = f"inner_angle = {outer}"
        lines.append(line)
    (zone_dir / "lighting" / f"{tod}-exact.toml").write_text("\n".join(lines) + "\n")
    return f"{tod}-exact"


def cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def bake_zone(zone_dir: Path, tod: str, out: Path, worker: Path) -> dict:
    """The project's own command, timed."""
    exe = Path(sys.executable).with_name("bakefarm")
    cmd = [
        str(exe) if exe.exists() else "bakefarm",
        "bake",
        str(zone_dir),
        "--tod",
        tod,
        "--out",
        str(out),
        "--quality",
        "final",
        "--threads",
        str(THREADS),
        "--worker",
        str(worker),
        "--no-progress",
    ]
    load0 = os.getloadavg()
    start, cpu0 = time.perf_counter(), cpu_children()
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - start, cpu_children() - cpu0
    return {
        "command": " ".join(cmd),
        "wall": wall,
        "cpu": cpu,
        "idle_wall": cpu / THREADS,
        "load_before": load0,
        "load_after": os.getloadavg(),
    }


def bake_times(zone_dir: Path, tods: list[str], out: Path, worker: Path) -> dict:
    """The zone's times of day in one pass (``bakefarm bake --tod a,b,...``), timed; per zone x
    time of day: the totals over the number of times."""
    if len(tods) < 2:
        raise SystemExit(f"--one-pass: {zone_dir.name} needs two or more times of day, got {', '.join(tods)}")
    exact = [exact_tod(zone_dir, t) for t in tods]
    b = bake_zone(zone_dir, ",".join(exact), out, worker)
    n = len(tods)
    return {
        **b,
        "tods": tods,
        "times": n,
        "wall_per_time": b["wall"] / n,
        "cpu_per_time": b["cpu"] / n,
        "idle_wall_per_time": b["idle_wall"] / n,
    }


TEXTURES = ("irradiance.exr", "ao.exr", "height.exr")


def same_textures(alone: Path, joint: Path) -> bool:
    """Whether a one-time bake and its time's folder of a one-pass bake wrote the same textures."""
    return all((alone / t).read_bytes() == (joint / t).read_bytes() for t in TEXTURES)


def read_levels(out: Path, levels: int) -> list[dict]:
    from bakefarm.slices import read_exr

    result = []
    for k in range(levels):
        ch, _, _ = read_exr(out / "slices" / f"irradiance_L{k}.exr")
        result.append(
            {
                "lum": lum(np.stack([ch["R"], ch["G"], ch["B"]], -1)),
                "valid": ch["valid"].astype(np.float64),
                # the stated error of the luminance: the channels' errors added (they are correlated)
                "se": lum(np.stack([ch["se.R"], ch["se.G"], ch["se.B"]], -1)),
            }
        )
    return result


def pick_texels(levels: list[dict], count: int, seed: int = SEED) -> dict:
    """``count`` free-space texels spread evenly over the levels (every free texel of a level
    that has fewer), deterministically: level, row, column, weight per texel."""
    per = math.ceil(count / len(levels))
    rows = []
    for k, lv in enumerate(levels):
        free = np.flatnonzero(lv["valid"].ravel() >= FREE)
        rng = np.random.default_rng([seed, k])
        take = np.sort(rng.choice(free, size=min(per, len(free)), replace=False)) if len(free) else free
        w = len(free) / max(len(take), 1)
        width = lv["valid"].shape[1]
        rows += [(k, int(i) // width, int(i) % width, w) for i in take]
    a = np.array(rows, dtype=np.float64).reshape(-1, 4)
    return {"level": a[:, 0].astype(int), "row": a[:, 1].astype(int), "col": a[:, 2].astype(int), "weight": a[:, 3]}


def footprints(zone: dict, texels: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per texel its footprint's corner (x0, z0), side and height (row 0 is z0, column 0 is x0)."""
    b = zone["bounds"]
    n = zone["resolution"] >> texels["level"]
    sx, sz = (b["x1"] - b["x0"]) / n, (b["z1"] - b["z0"]) / n
    corner = np.column_stack([b["x0"] + texels["col"] * sx, b["z0"] + texels["row"] * sz])
    height = np.asarray(zone["levels"], dtype=np.float64)[texels["level"]]
    return corner, np.column_stack([sx, sz]), height


# --------------------------------------------------------------------------- Mitsuba's texels


class MitsubaTexels:
    """Area-averaged texel values from Mitsuba: each sample a uniform point of the footprint at the
    level's height and one uniform direction (``MitsubaReference.estimate`` with one ray a point)."""

    def __init__(self, job: dict, corner, side, height, work: Path):
        from ..reference.mitsuba_ref import MitsubaReference

        self.mi = MitsubaReference(job, work)
        self.corner, self.side, self.height = corner, side, height
        self.cpu = 0.0
        self.samples = 0
        self.calls = 0
        self.mi.estimate(np.column_stack([corner[:4, 0], height[:4], corner[:4, 1]]), 1, seed=1)  # compile once

    def round(self, sums: TexelSums, texels: np.ndarray, per_texel: int) -> None:
        idx_all = np.repeat(texels, per_texel)
        for b0 in range(0, len(idx_all), BATCH):
            idx = idx_all[b0 : b0 + BATCH]
            self.calls += 1
            rng = np.random.default_rng([SEED, self.calls])
            u = rng.random((len(idx), 2))
            pts = np.column_stack(
                [
                    self.corner[idx, 0] + u[:, 0] * self.side[idx, 0],
                    self.height[idx],
                    self.corner[idx, 1] + u[:, 1] * self.side[idx, 1],
                ]
            )
            r = self.mi.estimate(pts, 1, seed=self.calls, batch_rays=BATCH)
            self.cpu += r["cpu"]
            self.samples += len(idx)
            sums.add(idx, r["mean"], r["n"] > 0)


def mitsuba_reference(
    mt: MitsubaTexels, texels: int, ref_se: float, ref_max: int, cpu_budget: float, log=print
) -> dict:
    """The reference rounds (module docstring, step 3)."""
    everyone = np.arange(texels)
    prefixes, curve = [], TexelSums(texels)
    for r in CURVE_ROUNDS:
        mt.round(curve, everyone, r)
        prefixes.append((int(curve.taken[0]), _copy(curve)))
    rest = TexelSums(texels)
    mt.round(rest, everyone, BASE_REF)
    while True:
        full = curve.merged(rest)
        m = full.mean_lum()
        rel = np.sqrt(full.se2()) / np.maximum(m, FLOOR * m.mean())
        todo = np.flatnonzero((rel > ref_se) & (full.taken + ROUND <= ref_max))
        log(
            f"   reference: {int(full.taken.min())}-{int(full.taken.max())} samples a texel, "
            f"rel se median {np.median(rel) * 100:.2f} % max {rel.max() * 100:.2f} %, "
            f"{len(todo)} above {ref_se * 100:.2g} %, Mitsuba CPU {mt.cpu:.0f} s"
        )
        if not len(todo) or mt.cpu >= cpu_budget:
            break
        mt.round(rest, todo, ROUND)
    return {"prefixes": prefixes, "rest": rest, "full": full, "rel_se": rel}


def compare_bake(out: Path, texels: dict, full: TexelSums, weights, log=print) -> dict:
    """Another bake of the same zone and lighting (other settings) against the same reference
    at the same texels: its error and rms z (texels it holds partly solid are left out)."""
    levels = read_levels(out, max(texels["level"].tolist()) + 1)
    pick = list(zip(texels["level"], texels["row"], texels["col"], strict=True))
    value = np.array([levels[k]["lum"][r, c] for k, r, c in pick])
    stated = np.array([levels[k]["se"][r, c] for k, r, c in pick])
    free = np.array([levels[k]["valid"][r, c] >= FREE for k, r, c in pick])
    err = texel_errors(value[free], full.mean_lum()[free], full.se2()[free], weights[free])
    z = (value - full.mean_lum()) / np.sqrt(stated**2 + full.se2() + 1e-300)
    row = {"texels": int(free.sum()), "median": err["median"], "p95": err["p95"], "rms": err["rms"],
           "rms_z": float(np.sqrt(np.mean(z[free] ** 2)))}
    log(f"   compared {out}: {row['texels']} texels, median {100 * row['median']:.2f} %, p95 "
        f"{100 * row['p95']:.2f} %, rms {100 * row['rms']:.2f} %, rms z {row['rms_z']:.2f}")
    return row


def _copy(s: TexelSums) -> TexelSums:
    return s.merged(TexelSums(len(s.n)))


# --------------------------------------------------------------------------- one case


def run_case(zones_dir: Path, zone_name: str, tod: str, work: Path, worker: Path, args, log=print) -> dict:
    zone_dir = zones_dir / zone_name
    exact = exact_tod(zone_dir, tod)
    out = work / f"{zone_name}-{tod}"
    if args.reuse:
        out, bake = (
            Path(args.reuse),
            {
                "command": f"(reused {args.reuse})",
                "wall": None,
                "cpu": None,
                "idle_wall": None,
                "load_before": os.getloadavg(),
                "load_after": os.getloadavg(),
            },
        )
    else:
        shutil.rmtree(out, ignore_errors=True)
        bake = bake_zone(zone_dir, exact, out, worker)
        log(
            f"   bake: wall {bake['wall']:.1f} s, CPU {bake['cpu']:.1f} s (idle wall {bake['idle_wall']:.1f} s), "
            f"load {bake['load_before'][0]:.1f} -> {bake['load_after'][0]:.1f}"
        )
    jobs = [json.loads(line) for line in (out / "jobs" / "jobs.jsonl").read_text().splitlines() if line.strip()]
    job = next(j for j in jobs if j["product"] == "irradiance")
    zone = job["zone"]
    levels = read_levels(out, len(zone["levels"]))
    texels = pick_texels(levels, args.ref_texels)
    corner, side, height = footprints(zone, texels)
    t0 = time.perf_counter()
    mt = MitsubaTexels(job, corner, side, height, work / f"mitsuba-{zone_name}-{tod}")
    ref = mitsuba_reference(mt, len(height), args.ref_se, args.ref_max, args.ref_cpu, log)
    w = texels["weight"]
    full = ref["full"]
    baker = np.array(
        [levels[k]["lum"][r, c] for k, r, c in zip(texels["level"], texels["row"], texels["col"], strict=True)]
    )
    err = texel_errors(baker, full.mean_lum(), full.se2(), w)
    err["interval"] = bootstrap_interval(baker, full.mean_lum(), full.se2(), w, texels["level"])
    stated = np.array(
        [levels[k]["se"][r, c] for k, r, c in zip(texels["level"], texels["row"], texels["col"], strict=True)]
    )
    # Is the difference the noise the baker states? z = d / sqrt(se_baker^2 + se_ref^2), rms 1 when it is.
    z = (baker - full.mean_lum()) / np.sqrt(stated**2 + full.se2() + 1e-300)
    per_level = {}
    for k in sorted(set(texels["level"].tolist())):
        m = texels["level"] == k
        e = texel_errors(baker[m], full.mean_lum()[m], full.se2()[m], floor=FLOOR)
        per_level[k] = {
            "texels": int(m.sum()),
            "median": e["median"],
            "p95": e["p95"],
            "rms_z": float(np.sqrt(np.mean(z[m] ** 2))),
            "bias_z": float(np.mean(z[m]) * math.sqrt(m.sum())),
        }
    compared = {str(d): compare_bake(Path(d), texels, full, w, log) for d in (args.compare or [])}
    # Mitsuba's own curve: prefixes against the rest.
    rest = ref["rest"]
    curve = []
    for n, s in ref["prefixes"]:
        e = texel_errors(s.mean_lum(), rest.mean_lum(), rest.se2(), w)
        curve.append({"n": n, "median": e["median"], "p95": e["p95"], "rms": e["rms"]})
    cpu_per_sample = mt.cpu / max(mt.samples, 1)
    zone_texels = sum((zone["resolution"] >> k) ** 2 for k in range(len(zone["levels"])))
    speed = {}
    for stat in ("median", "p95"):
        at = samples_at_error([c["n"] for c in curve], [c[stat] for c in curve], err[stat])
        mi_cpu = at["n"] * cpu_per_sample * zone_texels if at["n"] else None
        speed[stat] = {
            **at,
            "mitsuba_cpu": mi_cpu,
            "speedup": (mi_cpu / bake["cpu"]) if (mi_cpu and bake["cpu"]) else None,
        }
    return {
        "zone": zone_name,
        "tod": tod,
        "lighting": exact,
        "bake": bake,
        "settings": job["settings"],
        "samples": job["samples"],
        "error": err,
        "per_level": per_level,
        "compared": compared,
        "curve": curve,
        "speed": speed,
        "mitsuba": {
            "cpu": mt.cpu,
            "samples": mt.samples,
            "cpu_per_sample": cpu_per_sample,
            "minutes": (time.perf_counter() - t0) / 60,
        },
        "ref": {
            "samples_min": int(full.taken.min()),
            "samples_max": int(full.taken.max()),
            "rel_se_median": float(np.median(ref["rel_se"])),
            "rel_se_max": float(ref["rel_se"].max()),
        },
        "zone_texels": zone_texels,
        "per_texel": {
            "level": texels["level"].tolist(),
            "row": texels["row"].tolist(),
            "col": texels["col"].tolist(),
            "baker": baker.tolist(),
            "stated_se": stated.tolist(),
            "ref": full.mean_lum().tolist(),
            "ref_se": np.sqrt(full.se2()).tolist(),
        },
        "texels": len(height),
    }


# --------------------------------------------------------------------------- report


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.2f} %"


def _ci(e: dict, stat: str) -> str:
    iv = e.get("interval", {}).get(stat)
    return f" ({100 * iv[0]:.2f}-{100 * iv[1]:.2f})" if iv else ""


def _x(x) -> str:
    return "-" if x is None else f"{x:.1f}x"


def markdown(results: list[dict], commit: str, command: str) -> str:
    commits = sorted({r.get("commit", commit) for r in results})
    settings = results[0]["settings"] if results else "-"
    out = [
        f"Command: `{command}` at commit {', '.join(commits)}; worker "
        f"`{os.environ.get('BAKEFARM_WORKER', 'build')}`; final settings {settings}.",
        "",
        "| zone | time | commit | bake wall s | CPU s | CPU/2 s | load | texels | median | p95 | rms | "
        "ref se (median) | Mitsuba n at median | speed-up at median | at p95 |",
        "|---|---|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        b, e, s = r["bake"], r["error"], r["speed"]
        load = f"{b['load_before'][0]:.1f}-{b['load_after'][0]:.1f}"
        n = s["median"]["n"]
        out.append(
            f"| {r['zone']} | {r['tod']} | {r.get('commit', '-')} |"
            f" {_f(b['wall'])} | {_f(b['cpu'])} | {_f(b['idle_wall'])} | {load} | "
            f"{r['texels']} | {_pct(e['median'])}{_ci(e, 'median')} | {_pct(e['p95'])}{_ci(e, 'p95')} | "
            f"{_pct(e['rms'])} | "
            f"{_pct(e['ref_se_median'])} | {'-' if n is None else f'{n:,.0f}'}"
            f"{' (extrap.)' if s['median']['extrapolated'] else ''} | {_x(s['median']['speedup'])} | "
            f"{_x(s['p95']['speedup'])} |"
        )
    out += one_pass_table(results)
    out += ["", "Mitsuba's own error (median / p95) with n samples a texel, against the rest of its reference:", ""]
    for r in results:
        pts = ", ".join(f"{c['n']}: {_pct(c['median'])} / {_pct(c['p95'])}" for c in r["curve"])
        out.append(
            f"- {r['zone']} {r['tod']}: {pts}; slope {r['speed']['median']['slope']:.2f}; "
            f"{r['mitsuba']['cpu_per_sample'] * 1e6:.2f} CPU us a sample; reference "
            f"{r['ref']['samples_min']:,}-{r['ref']['samples_max']:,} samples a texel"
        )
    out += [
        "",
        "Per level (median / p95; rms of z = d / sqrt(stated se^2 + reference se^2), 1 when the"
        " difference is the noise the baker states):",
        "",
    ]
    for r in results:
        pts = ", ".join(
            f"L{k} ({v['texels']}): {_pct(v['median'])} / {_pct(v['p95'])}"
            + (f", rms z {v['rms_z']:.2f}" if "rms_z" in v else "")
            for k, v in r["per_level"].items()
        )
        out.append(f"- {r['zone']} {r['tod']}: {pts}")
    return "\n".join(out) + "\n"


def one_pass_table(results: list[dict]) -> list[str]:
    """The one-pass bakes (``--one-pass``) beside the one-time bakes of the same times in this run."""
    zones = {r["zone"]: r["one_pass"] for r in results if "one_pass" in r}
    if not zones:
        return []
    out = [
        "",
        "All times of day of the zone in one pass (`bakefarm bake ZONE --tod a,b,...`), per zone x time of day ="
        " the bake's figure / the number of times, beside the one-time bakes of the same run:",
        "",
        "| zone | times | commit | wall s | CPU s | CPU/2 s | load | per time: wall s | CPU s | CPU/2 s | "
        "one-time bakes: CPU s a time | CPU ratio | same bytes |",
        "|---|---|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---|",
    ]
    for zone, j in zones.items():
        alone = [r["bake"]["cpu"] for r in results if r["zone"] == zone and r["tod"] in j["tods"] and r["bake"]["cpu"]]
        full = len(alone) == j["times"]
        per_alone = sum(alone) / len(alone) if alone else None
        ratio = f"{sum(alone) / j['cpu']:.2f}x" if full else "-"
        same = ", ".join(f"{t}: {'yes' if v else 'NO'}" for t, v in j.get("same_bytes", {}).items()) or "-"
        out.append(
            f"| {zone} | {','.join(j['tods'])} | {j.get('commit', '-')} | {_f(j['wall'])} | {_f(j['cpu'])} | "
            f"{_f(j['idle_wall'])} | {j['load_before'][0]:.1f}-{j['load_after'][0]:.1f} | {_f(j['wall_per_time'])} | "
            f"{_f(j['cpu_per_time'])} | {_f(j['idle_wall_per_time'])} | {_f(per_alone)} | {ratio} | "
            f"{same} |"
        )
    return out


def _f(x) -> str:
    return "-" if x is None else f"{x:.1f}"


def _commit() -> str:
    try:
        root = Path(__file__).resolve().parents[3]
        return subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def cases(zones: str | None, times: str | None) -> list[tuple[str, str]]:
    if not zones and not times:
        return list(CASES)
    zs = zones.split(",") if zones else list(ZONE_NAMES)
    ts = times.split(",") if times else ["noon"]
    for z in zs:
        if z not in ZONE_NAMES:
            raise SystemExit(f"--zones: unknown zone {z!r} (one of {', '.join(ZONE_NAMES)})")
    return [(z, t) for z in zs for t in ts]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bakefarm_tools.bench.fullzone",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--zones", help="comma-separated zones (harbour, oldtown, downtown, delft)")
    p.add_argument("--times", help="comma-separated times of day (noon, dawn, night)")
    p.add_argument("--ref-texels", type=int, default=600, help="texels checked per case (spread over the levels)")
    p.add_argument("--ref-se", type=float, default=0.003, help="target relative standard error of the reference")
    p.add_argument("--ref-max", type=int, default=1 << 18, help="most reference samples a texel")
    p.add_argument(
        "--ref-cpu",
        type=float,
        default=600.0,
        help="Mitsuba CPU seconds per case after which the reference stops adding rounds",
    )
    p.add_argument("--out", type=Path, help="append each case's figures as a JSON line to this file")
    p.add_argument("--markdown", type=Path, help="write the tables to this file")
    p.add_argument("--reuse", help="an existing bake folder of the (single) case, not timed (debugging)")
    p.add_argument("--compare", action="append", metavar="BAKE_DIR",
                   help="another bake of the (single) case with other settings, checked against the same "
                   "reference at the same texels (repeatable)")
    p.add_argument(
        "--one-pass",
        nargs="?",
        const="",
        metavar="TIMES",
        help="also bake each zone's times of day in one pass (default: the zone's --times; or these, "
        "comma-separated) and give its CPU / wall time per zone x time of day beside the one-time bakes'",
    )
    args = p.parse_args(argv)
    if args.one_pass is not None and args.reuse:
        raise SystemExit("--one-pass and --reuse: the one-pass bake is compared with the one-time bakes of this run")
    from bakefarm.bake import find_worker

    from ..examples import create_examples

    worker = find_worker()
    command = "python -m bakefarm_tools.bench.fullzone " + " ".join(argv if argv is not None else sys.argv[1:])
    commit = _commit()
    results = []
    with tempfile.TemporaryDirectory(prefix="bakefarm-fullzone-") as tmp:
        work = Path(tmp)
        create_examples(work / "assets")
        todo = cases(args.zones, args.times)
        passes: dict[str, dict] = {}
        for zone, tod in todo:
            commit = _commit()  # other work may land on main between cases: each case names its own
            if args.one_pass is not None and zone not in passes:
                tods = args.one_pass.split(",") if args.one_pass else [t for z, t in todo if z == zone]
                print(
                    f"-- {zone} {','.join(tods)} in one pass (load average "
                    f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}, commit {commit})",
                    flush=True,
                )
                passes[zone] = bake_times(work / "assets" / "zones" / zone, tods, work / f"{zone}-one-pass", worker)
                passes[zone]["commit"] = commit
                j = passes[zone]
                print(
                    f"   one pass: wall {j['wall']:.1f} s, CPU {j['cpu']:.1f} s; per time of day: wall "
                    f"{j['wall_per_time']:.1f} s, CPU {j['cpu_per_time']:.1f} s (idle wall "
                    f"{j['idle_wall_per_time']:.1f} s), load {j['load_before'][0]:.1f} -> "
                    f"{j['load_after'][0]:.1f}",
                    flush=True,
                )
            print(
                f"-- {zone} {tod} (load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}, "
                f"{time.strftime('%H:%M:%S', time.gmtime())} UTC, commit {commit})",
                flush=True,
            )
            r = run_case(work / "assets" / "zones", zone, tod, work, worker, args, log=lambda s: print(s, flush=True))
            r["commit"] = commit
            if zone in passes and tod in passes[zone]["tods"]:
                same = same_textures(work / f"{zone}-{tod}", work / f"{zone}-one-pass" / f"{tod}-exact")
                passes[zone].setdefault("same_bytes", {})[tod] = same
                r["one_pass"] = passes[zone]
            results.append(r)
            print(
                f"   median {_pct(r['error']['median'])}, p95 {_pct(r['error']['p95'])}, speed-up "
                f"{_x(r['speed']['median']['speedup'])} (median), {_x(r['speed']['p95']['speedup'])} (p95)",
                flush=True,
            )
            if args.out:
                with args.out.open("a") as f:
                    f.write(json.dumps(r, default=_jsonable) + "\n")
            if args.markdown:
                args.markdown.write_text(markdown(results, commit, command))
    print(markdown(results, commit, command))
    return 0


def _jsonable(x):
    if isinstance(x, np.integer | np.floating):
        return x.item()
    raise TypeError(type(x))


if __name__ == "__main__":
    sys.exit(main())
