"""Turn a validated zone (+ lighting) into bake jobs (docs/job-format.md).

One (product, level) becomes one or more jobs: a level of ``resolution >> k``
texels a side that is bigger than the zone's ``bake.tile_size`` is cut into
tiles of at most ``tile_size`` texels a side, in row-major order (row = z).
``irradiance`` and ``ao`` are planned for every level, ``height`` only for
level 0.  ``ao`` and ``height`` depend on geometry only: their job ids carry
``geom`` instead of the time of day, so every time of day shares them.

Job ids: ``<zone>-<tod|geom>-<product>-L<k>-T<tx>_<ty>`` (tile column, row).

:func:`join_times` turns the jobs of several times of day into jobs that bake all of them in one
pass (a ``times`` array, docs/job-format.md "Times of day in one pass"); each time's tiles keep
their job ids and bytes.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path

from .estimators import IRRADIANCE_DEFAULTS, product_samples, product_settings, quality_settings
from .zones import Lighting, Zone

__all__ = [
    "JOB_SCHEMA",
    "PRODUCTS",
    "GEOMETRY_PRODUCTS",
    "parse_products",
    "levels_for",
    "tiles_for",
    "count_jobs",
    "job_id",
    "plan_jobs",
    "group_jobs",
    "join_times",
    "TIMES_PART",
    "write_jobs",
    "read_jobs",
]

JOB_SCHEMA = "bakefarm.job/1"
PRODUCTS = ("irradiance", "ao", "height")
GEOMETRY_PRODUCTS = ("ao", "height")  # do not depend on the time of day


def parse_products(spec: str | Iterable[str]) -> tuple[str, ...]:
    """``"irradiance,ao"`` -> ``("irradiance", "ao")`` in canonical order, validated."""
    items = [p.strip() for p in spec.split(",")] if isinstance(spec, str) else [str(p).strip() for p in spec]
    items = [p for p in items if p]
    if not items:
        raise ValueError("no products given")
    for p in items:
        if p not in PRODUCTS:
            raise ValueError(f"unknown product {p!r} (expected one of {', '.join(PRODUCTS)})")
    return tuple(p for p in PRODUCTS if p in items)


def levels_for(zone: Zone, product: str) -> list[int]:
    """The levels a product is baked at."""
    if product == "height":
        return [0]
    return list(range(zone.num_levels))


def tiles_for(size: int, tile_size: int) -> list[dict]:
    """Tiles covering a ``size`` x ``size`` level, row-major, each at most ``tile_size`` a side."""
    if size < 1 or tile_size < 1:
        raise ValueError("size and tile_size must be positive")
    out = []
    for ty, y in enumerate(range(0, size, tile_size)):
        for tx, x in enumerate(range(0, size, tile_size)):
            out.append({
                "x": x,
                "y": y,
                "width": min(tile_size, size - x),
                "height": min(tile_size, size - y),
                "tx": tx,
                "ty": ty,
            })
    return out


def count_jobs(zone: Zone, products: Sequence[str] | str = PRODUCTS) -> int:
    """How many jobs :func:`plan_jobs` makes, by arithmetic (nothing is built)."""
    return sum(((zone.level_size(k) + zone.bake.tile_size - 1) // zone.bake.tile_size) ** 2
               for p in parse_products(products) for k in levels_for(zone, p))


def job_id(zone: Zone | str, tod: str | None, product: str, level: int, tx: int, ty: int) -> str:
    name = zone if isinstance(zone, str) else zone.name
    part = "geom" if product in GEOMETRY_PRODUCTS or tod is None else tod
    return f"{name}-{part}-{product}-L{level}-T{tx}_{ty}"


def plan_jobs(
    zone: Zone,
    lighting: Lighting | None,
    products: Sequence[str] | str = PRODUCTS,
    quality: str = "preview",
    out_dir: Path | str | None = None,
    *,
    samples: int | None = None,
    max_jobs: int | None = None,
) -> list[dict]:
    """All jobs of one bake, grouped by (product, level) in canonical order.

    ``samples`` overrides the quality's sample count (for every product; without it each
    product takes :func:`bakefarm.estimators.product_samples` of the quality's).  If ``out_dir`` is given
    the jobs are also written to ``out_dir/jobs/jobs.jsonl``.  More than ``max_jobs``
    jobs: ValueError before any is built.
    """
    products = parse_products(products)
    if max_jobs is not None and (n_jobs := count_jobs(zone, products)) > max_jobs:
        raise ValueError(f"{zone.name}: {n_jobs:,} jobs ({', '.join(products)}), more than the {max_jobs:,} "
                         "one bake may have: raise [bake] tile_size")
    if "irradiance" in products and lighting is None:
        raise ValueError("the irradiance product needs a lighting file (time of day)")
    n = zone.samples(quality) if samples is None else int(samples)
    if n < 1:
        raise ValueError(f"samples must be at least 1, got {n}")
    zone_block = zone.job_zone()
    lighting_block = lighting.to_job() if lighting is not None else None
    tod = lighting.name if lighting is not None else None
    jobs: list[dict] = []
    for product in products:
        for level in levels_for(zone, product):
            for t in tiles_for(zone.level_size(level), zone.bake.tile_size):
                job = {
                    "schema": JOB_SCHEMA,
                    "job_id": job_id(zone, tod, product, level, t["tx"], t["ty"]),
                    "zone": zone_block,
                }
                if product == "irradiance":
                    job["lighting"] = lighting_block
                job.update({
                    "product": product,
                    "level": level,
                    "tile": {"x": t["x"], "y": t["y"], "width": t["width"], "height": t["height"]},
                    "samples": n if samples is not None else product_samples(product, quality, n),
                    "seed": zone.bake.seed,
                    "settings": {**zone.bake.to_job(),
                                 **({**IRRADIANCE_DEFAULTS, **quality_settings(quality, lighting_block, level, zone)}
                                    if product == "irradiance" else product_settings(product, quality, level))},
                })
                jobs.append(job)
    if out_dir is not None:
        write_jobs(jobs, Path(out_dir) / "jobs" / "jobs.jsonl")
    return jobs


TIMES_PART = "times"  # the job id part of a job that bakes several times of day


def join_times(plans: Sequence[Sequence[dict]]) -> list[dict]:
    """The jobs of several times of day (``plans[i]``: :func:`plan_jobs` of time i, same zone,
    products, quality and samples) as one list: the irradiance jobs of a tile, equal but for
    their id and lighting, become one job with ``times`` ([{job_id, lighting}], in the order
    of ``plans``) whose id says ``times`` instead of the time of day; jobs of geometry products
    appear once.  A single time of day, or jobs that differ otherwise, stay as they were."""
    if len(plans) < 2:
        return [dict(j) for p in plans for j in p]
    out: list[dict] = []
    seen: set[str] = set()
    for jobs in zip(*plans, strict=True):
        first = jobs[0]
        if first["product"] == "irradiance" and all(_same_but_lighting(first, j) for j in jobs[1:]):
            joint = {k: v for k, v in first.items() if k not in ("job_id", "lighting")}
            joint["job_id"] = job_id(first["zone"]["name"], TIMES_PART, "irradiance", first["level"],
                                     *_tile_index(first["job_id"]))
            joint["times"] = [{"job_id": j["job_id"], "lighting": j["lighting"]} for j in jobs]
            out.append(joint)
            continue
        for j in jobs:
            if j["job_id"] not in seen:  # ao and height: one job for every time of day
                seen.add(j["job_id"])
                out.append(j)
    return out


def _same_but_lighting(a: dict, b: dict) -> bool:
    strip = ("job_id", "lighting")
    return {k: v for k, v in a.items() if k not in strip} == {k: v for k, v in b.items() if k not in strip}


def _tile_index(jid: str) -> tuple[int, int]:
    tx, ty = jid.rsplit("-T", 1)[1].split("_")
    return int(tx), int(ty)


def group_jobs(jobs: Iterable[dict]) -> dict[tuple[str, int], list[dict]]:
    """``{(product, level): [jobs...]}`` in first-seen order."""
    out: dict[tuple[str, int], list[dict]] = {}
    for j in jobs:
        out.setdefault((j["product"], j["level"]), []).append(j)
    return out


def write_jobs(jobs: Iterable[dict], path: Path | str) -> Path:
    """Write jobs as JSON lines (one compact, key-sorted document a line)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "".join(json.dumps(j, sort_keys=True, separators=(",", ":")) + "\n" for j in jobs)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path


def read_jobs(path: Path | str) -> list[dict]:
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]
