"""Baker against Mitsuba at the same points: the agreement cases of the test suite and report."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from bakefarm.zones import load_lighting, load_zone

from .compare import agreement
from .mitsuba_ref import MitsubaReference
from .points import baker_points, job_for_files, job_for_zone

__all__ = ["CORNELL", "exact_lighting", "zone_points", "cornell_case", "zone_case", "run_case"]

CORNELL = Path(__file__).resolve().parents[3].parent / "shared" / "scenes" / "cornell" / "CornellBox-Original.obj"


def exact_lighting(lighting: dict) -> dict:
    """The lighting both renderers model identically: a delta sun (no angular radius) and
    hard-edged spot lights (Mitsuba's falloff curve differs from the baker's smoothstep)."""
    out = copy.deepcopy(lighting)
    if out.get("sun"):
        out["sun"]["angular_radius"] = 0.0
    for s in out.get("spot_lights", []):
        s["cos_inner"] = s["cos_outer"]
    return out


def zone_points(zone, n: int, seed: int, heights=(1.0, 2.0, 4.0, 8.0, 15.0), region: float = 0.6) -> np.ndarray:
    """``n`` random points over the central ``region`` of the zone's footprint at the given heights."""
    rng = np.random.default_rng(seed)
    b = zone.bounds
    cx, cz = (b.x0 + b.x1) / 2, (b.z0 + b.z1) / 2
    hx, hz = b.width * region / 2, b.depth * region / 2
    return np.column_stack([rng.uniform(cx - hx, cx + hx, n),
                            rng.choice(np.asarray(heights, dtype=float), n) + rng.uniform(0, 0.5, n),
                            rng.uniform(cz - hz, cz + hz, n)])


def cornell_case(n: int = 300, seed: int = 1) -> tuple[dict, np.ndarray]:
    job = job_for_files([CORNELL], (-1.1, -1.1, 1.1, 1.1), {"sky": {"type": "constant", "radiance": [0, 0, 0]}},
                        name="cornell")
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-0.95, 0.95, n), rng.uniform(0.05, 1.9, n), rng.uniform(-0.95, 0.95, n)])
    return job, pts


def zone_case(zone_dir: Path | str, tod: str, n: int = 300, seed: int = 1, **kw) -> tuple[dict, np.ndarray]:
    zone = load_zone(zone_dir)
    lighting = load_lighting(zone, tod)
    job = job_for_zone(zone, lighting)
    job["lighting"] = exact_lighting(job["lighting"])
    return job, zone_points(zone, n, seed, **kw)


def run_case(worker, job: dict, points: np.ndarray, workdir: Path | str, spp_baker: int, spp_mitsuba: int,
             seed: int = 7, threads: int | None = None) -> dict:
    """Both renderers at the points; statistics over the points valid (free space) in both."""
    work = Path(workdir)
    b = baker_points(worker, job, points, spp_baker, work, threads=threads, tag=job["job_id"])
    ref = MitsubaReference(job, work / f"{job['job_id']}-mitsuba")
    m = ref.estimate(points, spp_mitsuba, seed=seed)
    ok = (b["valid"] >= 0.999) & (m["valid"] >= 0.999)
    stats = agreement(b, m, ok)
    stats.update({"baker_seconds": b["seconds"], "mitsuba_seconds": m["seconds"],
                  "mitsuba_load_seconds": ref.load_seconds, "baker_load_seconds": b["load_seconds"],
                  "triangles": ref.triangles, "candidates": len(points)})
    return {"stats": stats, "baker": b, "mitsuba": m, "mask": ok}
