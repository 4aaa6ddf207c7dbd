"""The baker: raw Embree throughput against the baker's effective ray rate on the same scene,
texels per second, and the wall time and peak memory of whole-zone bakes."""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import time
from pathlib import Path

from bakefarm.bake import bake, find_worker
from bakefarm.plan import plan_jobs
from bakefarm.zones import load_lighting, load_zone

from ..examples import create_examples

NAME = "baker"
ZONE = "downtown"
TOD = "noon"


def _bench_job(zone, lighting, samples: int) -> dict:
    """A 128x128 tile at the centre of level 0: streets, towers and their bounce light."""
    job = next(j for j in plan_jobs(zone, lighting, ["irradiance"], "final", samples=samples)
               if j["level"] == 0)
    size = zone.level_size(0)
    tile = min(128, size)
    job["tile"] = {"x": (size - tile) // 2, "y": (size - tile) // 2, "width": tile, "height": tile}
    job["job_id"] = "bench"
    return job


def _timed_bake(zone_dir: Path, out: Path, quality: str) -> tuple[float, int]:
    start = time.perf_counter()
    result = bake(zone_dir, TOD, out, quality=quality, progress=False)
    seconds = time.perf_counter() - start
    texels = sum(j["tile"]["width"] * j["tile"]["height"] for j in result.jobs)
    return seconds, texels


def run(workdir: Path) -> str:
    worker = find_worker()
    create_examples(workdir / "assets")
    zone_dir = workdir / "assets" / "zones" / ZONE
    zone = load_zone(zone_dir)
    lighting = load_lighting(zone, TOD)

    job_path = workdir / "bench-job.json"
    job_path.write_text(json.dumps(_bench_job(zone, lighting, samples=64)))
    out = subprocess.run([str(worker), "bench", "--job", str(job_path)], check=True,
                         capture_output=True, text=True).stdout
    embree = json.loads(out)

    rows = []
    for quality in ("preview", "final"):
        seconds, texels = _timed_bake(zone_dir, workdir / f"bake-{quality}", quality)
        rows.append((quality, zone.samples(quality), seconds, texels))
    peak_mib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024

    cpu = platform.processor() or platform.machine()
    lines = [
        "## Baker",
        "",
        f"Command: `make bench` (python -m bakefarm_tools.bench baker); zone `{ZONE}` at `{TOD}`, "
        f"{embree['triangles']} triangles, {os.cpu_count()} cores ({cpu}).",
        "",
        "Embree against the baker on the same scene (a 128x128 level-0 tile, 64 samples per texel):",
        "",
        "| measure | value |",
        "|---|---|",
        f"| raw rtcIntersect1, incoherent | {embree['raw_intersect_rays_per_s'] / 1e6:.2f} M rays/s |",
        f"| raw rtcOccluded1, incoherent | {embree['raw_occluded_rays_per_s'] / 1e6:.2f} M rays/s |",
        f"| baker, effective (all rays of the bake / bake time) | {embree['bake_rays_per_s'] / 1e6:.2f} M rays/s |",
        f"| **ratio** (raw time for the bake's own ray mix / bake time) | **{embree['effective_ratio']:.3f}** |",
        f"| texels/s in that bake | {embree['bake_texels_per_s']:.0f} |",
        f"| worker peak memory (bench) | {embree['peak_rss_mib']:.0f} MiB |",
        "",
        "Whole zone and time of day (irradiance + AO + height, every level, through `bakefarm bake`):",
        "",
        "| quality | samples/texel | texels | wall time | texels/s |",
        "|---|---|---|---|---|",
    ]
    for quality, samples, seconds, texels in rows:
        lines.append(f"| {quality} | {samples} | {texels} | {seconds:.1f} s | {texels / seconds:.0f} |")
    lines += ["", f"Peak memory of the worker over these bakes: {peak_mib:.0f} MiB."]
    return "\n".join(lines)
