"""Commit-triggered rebakes: commit-to-check-in latency of the demo edit, split into detection,
planning, baking, assembly and check-in, and the farm's overhead against its baking time.

The demo's setup (bakefarm_tools.demo) with two example zones: a bare remote and a clone, the
scheduler with the watcher inside (SQLite, local store), two local workers.  After the first
check-in, the demo edit -- a building moved in one zone (3 times of day + AO + height) and the
sun of one time of day turned in the other (1 product) -- is pushed and announced by a signed
webhook, ``ROUNDS`` times (each edit different, so nothing is a cache hit).  Baseline in the
same run: ``bakefarm bake`` of the same six products on this machine with all cores.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

NAME = "vcs"
ZONES = ["harbour", "oldtown"]
SAMPLES = 4
ROUNDS = 3
PARTS = ("detection", "planning", "baking", "assembly", "check-in", "waiting", "total")


def _local_baseline(work: Path, products: list[str], samples: int) -> float:
    """Wall time of ``bakefarm bake`` of the same products (one process per product, all cores)."""
    from bakefarm.bake import bake

    t0 = time.perf_counter()
    for i, key in enumerate(products):
        parts = key.split("/")
        zone, tod, product = (parts[0], parts[1], parts[2]) if len(parts) == 3 else (parts[0], None, parts[1])
        bake(work / "zones" / zone, tod, work.parent / f"baseline-{i}", quality="preview", products=(product,),
             samples=samples, progress=False)
    return time.perf_counter() - t0


def run(workdir: Path) -> str:
    from bakefarm.zones import load_zone

    from ..demo import DemoFarm, git, latency, move_building, turn_sun

    demo = DemoFarm(workdir / "demo", zones=ZONES, samples=SAMPLES, workers=2, log=lambda s: None)
    demo.make_repo()
    first = git(demo.work, "rev-parse", "HEAD")
    rows = []
    try:
        demo.start()
        t0 = time.time()
        rec0 = demo.wait_checkin(first, progress=False)
        first_s = time.time() - t0
        for r in range(ROUNDS):
            git(demo.work, "pull", "-q", "--no-rebase", "origin", "main")
            zdir = demo.work / "zones" / ZONES[0]
            b = load_zone(zdir).bounds
            move_building(zdir / "geometry" / "buildings.glb", 4.0 + r, (b.x0, b.z0, b.x1, b.z1))
            turn_sun(demo.work / "zones" / ZONES[1] / "lighting" / "dawn.toml", 25.0 + 5 * r)
            git(demo.work, "add", "-A")
            git(demo.work, "commit", "-q", "-m", f"bench edit {r}")
            git(demo.work, "push", "-q", "origin", "main")
            pushed = time.time()
            sha = git(demo.work, "rev-parse", "HEAD")
            demo.webhook()
            rec = demo.wait_checkin(sha, progress=False)
            rows.append((rec, latency(rec, pushed)))
    finally:
        demo.stop()
    products = rows[-1][0]["products"]
    git(demo.work, "pull", "-q", "--no-rebase", "origin", "main")
    baseline = _local_baseline(demo.work, products, SAMPLES)

    med = {p: statistics.median(timing[p] for _, timing in rows) for p in PARTS}
    overhead = statistics.median(timing["total"] - timing["baking"] for _, timing in rows)
    vcs_only = statistics.median(timing["detection"] + timing["planning"] + timing["check-in"] + timing["waiting"]
                                 for _, timing in rows)
    ratio = statistics.median(timing["total"] for _, timing in rows) / baseline
    lines = [
        "## Commit-triggered rebakes (bakefarm_tools.bench.vcs)",
        "",
        f"{os.cpu_count()} cores; zones {', '.join(ZONES)} of the examples (512 texels, 9 levels) at "
        f"{SAMPLES} samples a texel; the scheduler with the watcher, 2 local workers; "
        f"first start (all {len(rec0['products'])} products baked and checked in): {first_s:.1f} s.",
        "",
        f"The demo edit ({len(products)} products: {', '.join(products)}) pushed and announced by a "
        f"signed webhook, {ROUNDS} rounds (seconds):",
        "",
        "| round | " + " | ".join(PARTS) + " |",
        "|---|" + "---:|" * len(PARTS),
    ]
    for i, (_, timing) in enumerate(rows):
        lines.append(f"| {i + 1} | " + " | ".join(f"{timing[p]:.2f}" for p in PARTS) + " |")
    lines.append("| median | " + " | ".join(f"{med[p]:.2f}" for p in PARTS) + " |")
    lines += [
        "",
        "detection: push to fetch (webhook; polling adds up to the poll interval); planning: fetch to the "
        "bakes queued (walk, zone materialisation, validation, hashing, blob upload, job planning); baking: "
        "bakes queued to their last job done (leases, workers, uploads); assembly: last job to the last "
        "bake assembled (stitch, fill, mip-packed textures, previews; the scheduler's one assembler "
        "thread); check-in: results fetched from the store, commit built on the fetched head, pushed; "
        "waiting: the watcher's poll gaps between those.",
        "",
        f"Farm overhead, median of the rounds: everything but baking (total - baking) {overhead:.2f} s = "
        f"{overhead / med['baking']:.2f} of the baking time, of which the watcher's own part (detection + "
        f"planning + check-in + waiting) {vcs_only:.2f} s = {vcs_only / med['baking']:.3f} and the rest the "
        f"assembly tail.  Commit-to-check-in {med['total']:.2f} s against `bakefarm bake` of the same "
        f"products on this machine (which assembles too) {baseline:.2f} s: ratio {ratio:.2f}.",
    ]
    return "\n".join(lines)
