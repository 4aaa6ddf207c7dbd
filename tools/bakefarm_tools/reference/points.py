"""The baker's A(p) at exact points (``bakefarm-worker points``) and job documents for scenes."""

from __future__ import annotations

import json
import resource
import subprocess
import time
from pathlib import Path

import numpy as np

from bakefarm.plan import JOB_SCHEMA

__all__ = ["job_for_zone", "job_for_files", "baker_points"]


def job_for_zone(zone, lighting, samples: int = 64, settings: dict | None = None, level: int = 0,
                 product: str = "irradiance", tile: dict | None = None) -> dict:
    """A job document for a validated zone and lighting (``bakefarm.zones``), with the settings
    the planner gives every irradiance job (``bakefarm.estimators.IRRADIANCE_DEFAULTS``), so the
    references check the defaults."""
    from bakefarm.estimators import IRRADIANCE_DEFAULTS

    own = IRRADIANCE_DEFAULTS if product == "irradiance" else {}
    job = {
        "schema": JOB_SCHEMA,
        "job_id": f"{zone.name}-{lighting.name if lighting else 'geom'}-{product}-ref",
        "zone": zone.job_zone(),
        "product": product,
        "level": level,
        "tile": tile or {"x": 0, "y": 0, "width": 1, "height": 1},
        "samples": samples,
        "seed": zone.bake.seed,
        "settings": {**zone.bake.to_job(), **own, **(settings or {})},
    }
    if lighting is not None:
        job["lighting"] = lighting.to_job()
    return job


def job_for_files(paths, bounds, lighting: dict, samples: int = 64, settings: dict | None = None,
                  resolution: int = 8, levels=(1.0,), name: str = "scene", level: int = 0,
                  tile: dict | None = None, seed: int = 1) -> dict:
    """A job document for loose geometry files (OBJ/glTF), e.g. the Cornell box."""
    x0, z0, x1, z1 = bounds
    return {
        "schema": JOB_SCHEMA,
        "job_id": f"{name}-ref",
        "zone": {"name": name, "bounds": {"x0": x0, "z0": z0, "x1": x1, "z1": z1},
                 "resolution": resolution, "levels": [float(h) for h in levels],
                 "geometry": [{"path": str(Path(p).absolute())} for p in paths]},
        "lighting": lighting,
        "product": "irradiance",
        "level": level,
        "tile": tile or {"x": 0, "y": 0, "width": 1, "height": 1},
        "samples": samples,
        "seed": seed,
        "settings": {"max_bounces": 64, "include_direct": False, "ao_radius": 10.0, **(settings or {})},
    }


def baker_points(worker, job: dict, points, samples: int, workdir: Path | str,
                 threads: int | None = None, tag: str = "points") -> dict:
    """A(p) from the C++ baker: ``mean``, ``stderr`` (n, 3), ``n``, ``taken``, ``valid``,
    ``seconds`` (estimation), ``wall`` (the whole command, scene load included)."""
    work = Path(workdir)
    work.mkdir(parents=True, exist_ok=True)
    jp, pp, rp = work / f"{tag}-job.json", work / f"{tag}-points.json", work / f"{tag}-result.json"
    jp.write_text(json.dumps(job))
    pp.write_text(json.dumps({"points": np.asarray(points, dtype=float).reshape(-1, 3).tolist()}))
    cmd = [str(worker), "points", "--job", str(jp), "--points", str(pp), "--out", str(rp),
           "--samples", str(int(samples))]
    if threads is not None:
        cmd += ["--threads", str(int(threads))]
    start, cpu0 = time.perf_counter(), _cpu_children()
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:  # the worker names the job file and field; say it, not just the exit code
        raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr.strip() or done.stdout.strip()}")
    wall, cpu = time.perf_counter() - start, _cpu_children() - cpu0
    res = json.loads(rp.read_text())
    pts = res["points"]
    return {
        "mean": np.array([p["mean"] for p in pts], dtype=np.float64),
        "stderr": np.array([p["stderr"] for p in pts], dtype=np.float64),
        "n": np.array([p["n"] for p in pts], dtype=np.float64),
        "taken": np.array([p["taken"] for p in pts], dtype=np.float64),
        "valid": np.array([p["valid"] for p in pts], dtype=np.float64),
        "seconds": float(res["seconds"]),
        "cpu_seconds": float(res.get("cpu_seconds", res["seconds"])),
        "load_seconds": float(res["load_seconds"]),
        "wall": wall,
        "cpu": cpu,  # CPU seconds of the whole command (scene load included)
    }


def _cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime
