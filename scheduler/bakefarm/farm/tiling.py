"""The farm's tiling: the tile size of a bake chosen from the zone and the fleet, and the order
its jobs are handed out in (issue 14, "Farm overhead"; docs/farm.md, "Tiling").

A bake on the farm ends when its last job does.  Three things stretch that past (work / workers):

* every job has a fixed cost beside its baking -- lease, EXR write, upload, verification, the
  wait for the next lease -- about :data:`JOB_OVERHEAD_S` (measured by
  ``python -m bakefarm_tools.bench.farm_overhead``), so small tiles cost;
* the tail: when a worker runs out of jobs while another still bakes a large one, that worker
  idles.  Job costs are uneven -- a level-0 tile against the tiny top levels, and at final
  quality adaptive sampling stops open-sky texels early, so two tiles of one level differ up to
  10x (harbour at 512, 128-texel tiles: 0.35-4.2 s) -- so large tiles cost too;
* too few jobs for the fleet: a 512 zone cut at 128 texels has 21 full irradiance tiles, which
  16 workers cannot share evenly.

So each job gets a cost estimate (:func:`job_cost`: texels x samples x the product's seconds per
texel sample), the jobs are handed out longest first (:func:`order_jobs`; the queue leases a
bake's jobs in the order they were planned), and the tile size is the one among the zone's
``[bake] tile_size`` -- the largest tile a job bakes -- and its halvings down to
``MIN_TILE_SIZE`` whose simulated makespan on the fleet is the least (:func:`choose_tile_size`):
list scheduling in that order on ``workers`` workers, with each job's cost multiplied by a
seeded log-normal factor (the spread measured between tiles) and :data:`JOB_OVERHEAD_S` added,
averaged over :data:`DRAWS` draws.  Within 1 % or a quarter of a second the larger tile wins
(fewer jobs: fewer rows in the database, less dispatch shared with other bakes).
Deterministic: the same zone, quality and fleet give the same tiling.  Tiling never changes a
texel (the sample streams are keyed by texel: docs/slices.md), so the farm's bytes stay a local
bake's whatever the fleet.

One worker, or none online yet, keeps the zone's tile size (nothing to share); region bakes keep
it too (their supports are cut on the zone's tile grid: bakefarm.farm.region).  Assembly plans the
bake again with the tile size its jobs were cut at (:func:`planned_tile_size`).
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..plan import levels_for
from ..zones import MIN_TILE_SIZE, Zone

if TYPE_CHECKING:
    from ..queue.machine import Farm

__all__ = [
    "Fleet",
    "JOB_OVERHEAD_S",
    "SAMPLE_SECONDS",
    "fleet_of",
    "job_cost",
    "order_jobs",
    "candidate_sizes",
    "estimate_makespan",
    "choose_tile_size",
    "planned_tile_size",
]

#: fixed cost of one job on the farm beside its baking (s): lease, job parse, EXR write, upload,
#: verification, the gap to the next lease.  On a quiet machine the gap was 16-17 ms (bench farm,
#: harbour 128); bench farm_overhead at load 14-27 measured 58-123 ms gaps and 80-172 ms beside
#: the baking (docs/results.md, "Farm overhead"): a busier farm cuts larger tiles than this says
JOB_OVERHEAD_S = 0.04
#: seconds of one worker thread per texel and sample of the quality, by product: harbour 512 at
#: final quality, per-job times of `bakefarm-worker bake --jobs` on 2 threads, halved for a quiet
#: machine (irradiance includes adaptive sampling's early stops); what matters is their ratio to
#: JOB_OVERHEAD_S and to each other, not the machine's speed
SAMPLE_SECONDS = {"irradiance": 0.4e-6, "ao": 0.75e-6, "height": 0.5e-6}
#: spread of the real cost of equally sized tiles around the estimate (log-normal sigma)
COST_SPREAD = 0.7
#: draws of that spread per simulated schedule, and their seed
DRAWS = 8
SEED = 14
#: a candidate with more jobs than this is estimated without simulating it (work / workers + overhead)
SIMULATE_MAX_JOBS = 4096
#: a smaller tile must beat the best estimate by this fraction and by MIN_GAIN_S seconds: more
#: jobs also cost the scheduler and the other bakes sharing the fleet, which the estimate leaves out
PREFER_LARGER = 0.01
MIN_GAIN_S = 0.25


@dataclass(frozen=True)
class Fleet:
    """The workers a bake will share: how many take jobs at once, and their threads each."""

    workers: int
    threads: int = 1


def fleet_of(farm: Farm) -> Fleet:
    """The fleet online now (not signed off, seen within a lease): workers and their median threads."""
    online = [w for w in farm.list_workers() if w.get("online")]
    if not online:
        return Fleet(0, 1)
    threads = sorted(max(1, int(w.get("threads") or 1)) for w in online)
    return Fleet(len(online), threads[len(threads) // 2])


def job_cost(product: str, texels: int, samples: int, threads: int = 1) -> float:
    """Estimated baking seconds of one job (no fixed cost) on a worker of ``threads`` threads."""
    return texels * samples * SAMPLE_SECONDS.get(product, SAMPLE_SECONDS["irradiance"]) / max(1, threads)


def _job_texels(job: dict) -> int:
    return int(job["tile"]["width"]) * int(job["tile"]["height"])


def order_jobs(jobs: Sequence[dict]) -> list[dict]:
    """Longest first (by estimated cost; equal costs keep their planned order): a bake's queue
    order, so its last jobs are its smallest and no worker starts a large one at the end."""
    cost = [job_cost(j["product"], _job_texels(j), int(j["samples"])) for j in jobs]
    return [jobs[i] for i in sorted(range(len(jobs)), key=lambda i: -cost[i])]


def candidate_sizes(zone: Zone) -> list[int]:
    """The zone's tile size and its halvings down to MIN_TILE_SIZE, largest first (a tile size
    past level 0's side is that side: one tile)."""
    top = min(zone.bake.tile_size, zone.level_size(0))
    out = [top]
    while out[-1] // 2 >= MIN_TILE_SIZE:
        out.append(out[-1] // 2)
    return out


def _tile_texels(size: int, tile: int) -> Iterable[int]:
    """Texel counts of the tiles of one level (bakefarm.plan.tiles_for, by arithmetic)."""
    full, rest = divmod(size, tile)
    sides = [tile] * full + ([rest] if rest else [])
    for h in sides:
        for w in sides:
            yield w * h


def _costs(zone: Zone, product: str, samples: int, tile: int, threads: int) -> list[float]:
    return sorted(
        (
            job_cost(product, n, samples, threads)
            for k in levels_for(zone, product)
            for n in _tile_texels(zone.level_size(k), tile)
        ),
        reverse=True,
    )


def estimate_makespan(costs: Sequence[float], workers: int, overhead: float = JOB_OVERHEAD_S) -> float:
    """Mean simulated time until the last of ``costs`` (longest first) is done on ``workers``
    workers that each take the next job when free, every job's cost drawn around its estimate."""
    workers = max(1, workers)
    n = len(costs)
    if n > SIMULATE_MAX_JOBS or workers == 1:
        return (sum(costs) + n * overhead) / workers + (max(costs, default=0.0) if workers > 1 else 0.0)
    rng = random.Random(SEED)
    mu = -COST_SPREAD * COST_SPREAD / 2  # the factors' mean is 1
    total = 0.0
    for _ in range(DRAWS):
        free = [0.0] * workers
        for c in costs:
            t = heapq.heappop(free)
            heapq.heappush(free, t + c * math.exp(rng.gauss(mu, COST_SPREAD)) + overhead)
        total += max(free)
    return total / DRAWS


def choose_tile_size(zone: Zone, product: str, samples: int, fleet: Fleet | None, max_jobs: int | None = None) -> int:
    """The tile size for one product of ``zone`` at ``samples`` samples on ``fleet`` (see the
    module docstring); the zone's own with no fleet or one worker."""
    sizes = candidate_sizes(zone)
    if fleet is None or fleet.workers <= 1:
        return zone.bake.tile_size
    best: tuple[float, int] | None = None
    for tile in sizes:
        costs = _costs(zone, product, samples, tile, fleet.threads)
        if max_jobs is not None and len(costs) > max_jobs:
            break  # smaller tiles only make more jobs
        if best is not None and (sum(costs) + len(costs) * JOB_OVERHEAD_S) / fleet.workers >= best[0]:
            break  # even a perfect split is slower, and halving the tiles only adds jobs
        m = estimate_makespan(costs, fleet.workers)
        if best is None or m < min(best[0] * (1 - PREFER_LARGER), best[0] - MIN_GAIN_S):
            best = (m, tile)
    if best is None or best[1] == sizes[0]:
        return zone.bake.tile_size  # the zone's own (as written, even past level 0's side)
    return best[1]


def planned_tile_size(job_rows: Iterable[dict]) -> int | None:
    """The tile size a bake's jobs were cut at, from its job rows (``tile_w``, ``tile_h``) or
    documents: the widest tile (level 0's first tile is ``min(tile size, resolution)``, and a
    tile size past the resolution plans the same jobs).  None without jobs."""
    widest = 0
    for r in job_rows:
        if "tile_w" in r:
            widest = max(widest, int(r["tile_w"]), int(r["tile_h"]))
        else:
            widest = max(widest, int(r["tile"]["width"]), int(r["tile"]["height"]))
    return widest or None
