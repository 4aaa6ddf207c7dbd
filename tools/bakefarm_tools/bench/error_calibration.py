"""Is the baker's stated per-texel error honest? Stated standard error against the measured
seed-to-seed spread, per level, on the example zones (issue 13, item 1).

For each zone and level, a window of texels (or the whole level) is baked with pairs of
independent seeds at a fixed sample count (no adaptive stopping, which would make the error
and the value depend on each other). Per texel and colour channel, d = (x_a - x_b) / m and
s^2 = (se_a^2 + se_b^2) / m^2 with m the pair's mean: E[d^2] = E[s^2] when the stated error is
honest. The ratio is r = sqrt(sum s^2 / sum d^2) over the level's texels, with its standard
error from the delta method (texels are independent: each has its own sample streams).

``python -m bakefarm_tools.bench errors`` runs it on the full example zones (every texel of
every level) and prints the table; tests/test_error_estimate.py runs the same code on windows.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

NAME = "errors"
CHANNELS = ("R", "G", "B")


def ratio_with_error(s2: np.ndarray, d2: np.ndarray) -> tuple[float, float, int]:
    n = s2.size
    if n < 2 or not d2.sum() > 0:
        return math.nan, math.inf, n
    big_r = s2.mean() / d2.mean()
    # delta method for a ratio of means: var(R) = var(s2 - R d2) / (n mean(d2)^2)
    var_r = np.var(s2 - big_r * d2, ddof=1) / (n * d2.mean() ** 2)
    r = math.sqrt(big_r)
    return r, math.sqrt(var_r) / (2 * r), n


def _read(path: Path) -> dict:
    from bakefarm.slices import read_exr

    chans, _, _ = read_exr(path)
    return chans


def bake_windows(worker: Path, zone_dir: Path, tod: str, work: Path, samples: int, window: int | None,
                 pairs: Sequence[int], threads: int = 2, settings: dict | None = None, seed_base: int = 1000) -> dict:
    """Bake level k's window with pairs[k] seed pairs; {level: [(a, b), ...]} of channel dicts."""
    from bakefarm.plan import plan_jobs, write_jobs
    from bakefarm.zones import load_lighting, load_zone

    zone = load_zone(zone_dir)
    base = plan_jobs(zone, load_lighting(zone, tod), ("irradiance",), "preview", samples=samples)
    by_level: dict[int, dict] = {}
    for j in base:
        by_level.setdefault(j["level"], j)
    jobs = []
    for k, j in sorted(by_level.items()):
        size = zone.level_size(k)
        w = size if window is None else min(window, size)
        tile = {"x": (size - w) // 2, "y": (size - w) // 2, "width": w, "height": w}
        for p in range(pairs[min(k, len(pairs) - 1)]):
            for side in (0, 1):
                seed = seed_base + 2 * p + side
                jobs.append({**j, "job_id": f"{zone.name}-L{k}-p{p}-s{side}", "tile": tile, "seed": seed,
                             "settings": {**j["settings"], **(settings or {})}})
    out = work / zone.name
    path = write_jobs(jobs, out / "jobs.jsonl")
    subprocess.run([str(worker), "bake", "--jobs", str(path), "--out-dir", str(out), "--threads", str(threads)],
                   check=True, capture_output=True)
    result: dict[int, list] = {}
    for k in sorted(by_level):
        for p in range(pairs[min(k, len(pairs) - 1)]):
            a = _read(out / f"{zone.name}-L{k}-p{p}-s0.exr")
            b = _read(out / f"{zone.name}-L{k}-p{p}-s1.exr")
            result.setdefault(k, []).append((a, b))
    return {"levels": result, "min_valid_fraction": zone.bake.min_valid_fraction}


def zone_ratios(baked: dict) -> dict[int, tuple[float, float, int]]:
    out = {}
    for k, pairs in baked["levels"].items():
        s2, d2 = [], []
        for a, b in pairs:
            ok = (a["valid"] >= baked["min_valid_fraction"]) & (b["valid"] >= baked["min_valid_fraction"])
            for c in CHANNELS:
                m = 0.5 * (a[c] + b[c])
                use = ok & (m > 0) & (a["n"] > 0) & (b["n"] > 0)
                d2.append(((a[c][use] - b[c][use]) / m[use]) ** 2)
                s2.append((a[f"se.{c}"][use] ** 2 + b[f"se.{c}"][use] ** 2) / m[use] ** 2)
        out[k] = ratio_with_error(np.concatenate(s2).astype(np.float64), np.concatenate(d2).astype(np.float64))
    return out


def run(work: Path) -> str:
    from bakefarm_tools import examples

    worker = Path(os.environ.get("BAKEFARM_WORKER", "build/baker-worker/bakefarm-worker")).resolve()
    samples = int(os.environ.get("BAKEFARM_ERRORS_SAMPLES", "64"))
    window = os.environ.get("BAKEFARM_ERRORS_WINDOW")
    examples.create_examples(work / "examples")
    zones_dir = work / "examples" / "zones"
    rows = []
    t0 = time.monotonic()
    for zone_dir in sorted(p for p in zones_dir.iterdir() if (p / "zone.toml").is_file()):
        baked = bake_windows(worker, zone_dir, "noon", work / "bakes", samples,
                             int(window) if window else None, pairs=(1, 1, 1, 1, 2, 4, 16, 32, 64))
        for k, (r, se, n) in sorted(zone_ratios(baked).items()):
            rows.append((zone_dir.name, k, r, se, n))
    lines = [f"Stated error / measured seed-to-seed spread, noon, {samples} samples, "
             f"{'whole levels' if not window else f'{window} x {window} windows'} "
             f"(load average {os.getloadavg()[0]:.1f}, {time.monotonic() - t0:.0f} s)", "",
             "| zone | level | ratio | standard error | texel-channels |", "|---|---:|---:|---:|---:|"]
    lines += [f"| {z} | {k} | {r:.3f} | {se:.3f} | {n} |" for z, k, r, se, n in rows]
    return "\n".join(lines) + "\n\n" + json.dumps({"rows": rows})
