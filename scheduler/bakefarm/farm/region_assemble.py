"""Region bakes, assembly: the support's tiles -> stitched, filled, checked -> composited onto
the base commit's checked-in texture (docs/farm.md, "Region bakes").

:func:`assemble_region_bake` re-plans the bake from its stored inputs (the zone's files and
the base texture, ``@base/<texture>``), takes every tile it has -- its own done jobs, and the
done jobs with equal job documents of its growth bakes and of a whole-zone bake of the same
inputs -- and runs :func:`bakefarm.farm.region.resolve_support` from the bake's own tiles (the
first supports): each level's support is stitched and filled exactly as a whole level is
(bakefarm.slices), and grown while a footprint texel's fill square reaches past it.  When a
grown support has tiles nobody baked, it returns a :class:`Growth`: the job documents to bake
(the :class:`~bakefarm.farm.assemble.Assembler` queues them as a *growth bake* of this bake,
key :func:`growth_key`, and assembles again when it is done).  Otherwise every level's footprint
is composited into the base texture's level and written by
:func:`bakefarm.farm.region_output.write_region_outputs`.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..queue.bakes import job_doc_hash
from ..slices import VALUE_CHANNELS, SliceError, read_exr
from ..store import BlobStore
from ..texture import read_texture_levels
from .assemble import TileInvalid, assembly_dir, fetch_tile, publish
from .inputs import inputs_key
from .region import Rect, composite, resolve_support
from .region_plan import base_input, footprints_of, job_rect
from .submit import materialise, plan_bake, to_protocol

__all__ = ["GROWTH_SCHEMA", "GROWTH_REF", "growth_key", "Growth", "assemble_region_bake"]

GROWTH_SCHEMA = "bakefarm.region-growth/1"
#: the source_ref of a growth bake: this, then the region bake's id
GROWTH_REF = "region support of bake "


def growth_key(bake_id: str) -> str:
    """The key of a region bake's growth bakes (one key per region bake, every round)."""
    return hashlib.sha256(f"{GROWTH_SCHEMA}\0{bake_id}".encode()).hexdigest()


@dataclass
class Growth:
    """The supports need tiles nobody has baked: bake ``jobs`` (protocol job documents)."""

    jobs: list[dict]
    full_key: str  # the whole-zone key of the same inputs (its done results are reusable)
    supports: dict[int, Rect]

    @property
    def message(self) -> str:
        grown = ", ".join(f"L{k} {r.width}x{r.height}" for k, r in sorted(self.supports.items()))
        return (f"the fill reaches past the planned tiles: {len(self.jobs)} more tile"
                f"{'s' if len(self.jobs) != 1 else ''} to bake (supports {grown})")


def _doc_hash(doc: dict) -> str:
    return job_doc_hash(json.dumps(doc, sort_keys=True))  # as the queue stores a job's document


class _Tiles:
    """The tiles a region bake may use, fetched on first use and checked like any tile."""

    def __init__(self, store: BlobStore, folder: Path, product: str, jobs: Sequence[dict],
                 have: Mapping[str, str], own: set[str]):
        self.store, self.folder, self.product = store, folder, product
        self.have = dict(have)  # job id -> result sha256
        self.own = own  # the bake's own jobs (the others are other bakes' results of equal documents)
        self.by_level: dict[int, list[tuple[dict, Rect]]] = {}
        for j in jobs:
            self.by_level.setdefault(int(j["level"]), []).append((j, job_rect(j)))
        self.attrs: dict[str, Any] = {}

    def inside(self, level: int, rect: Rect) -> list[tuple[dict, Rect]]:
        return [(j, r) for j, r in self.by_level.get(level, []) if rect.contains(r)]

    def missing(self, level: int, rect: Rect) -> list[dict]:
        return [j for j, _ in self.inside(level, rect) if j["job_id"] not in self.have]

    def load(self, level: int, rect: Rect):
        """The raw stitched (values, valid) of ``rect``, or None when a tile is not baked."""
        inside = self.inside(level, rect)
        if any(j["job_id"] not in self.have for j, _ in inside):
            return None
        names = VALUE_CHANNELS[self.product]
        values = np.zeros((rect.height, rect.width, len(names)), np.float32)
        valid = np.zeros((rect.height, rect.width), np.float32)
        cover = np.zeros((rect.height, rect.width), np.int32)
        for j, r in inside:
            path = self.folder / f"{j['job_id']}.exr"
            if not path.is_file():
                sha = self.have[j["job_id"]]
                try:
                    fetch_tile(self.store, j["job_id"], sha, self.product, r.width, r.height, path)
                except TileInvalid as e:
                    if j["job_id"] in self.own:
                        raise  # the job is baked again (Assembler)
                    # another bake's result: out of the store, so the next round bakes it again
                    raise TileInvalid(j["job_id"], str(e), corrupt_blob=sha) from None
            try:
                chans, attrs, _ = read_exr(path)
            except SliceError as e:
                raise TileInvalid(j["job_id"], str(e)) from None
            for key in ("bakefarm:samples", "bakefarm:seed", "bakefarm:baker_version"):
                if key in attrs:
                    short = key.split(":", 1)[1]
                    if short in self.attrs and self.attrs[short] != attrs[key]:
                        raise TileInvalid(j["job_id"], f"header {key} = {attrs[key]!r} differs from other tiles "
                                                       f"({self.attrs[short]!r})")
                    self.attrs[short] = attrs[key]
            sl = (slice(r.y0 - rect.y0, r.y1 - rect.y0), slice(r.x0 - rect.x0, r.x1 - rect.x0))
            for i, c in enumerate(names):
                values[sl + (i,)] = chans[c]
            valid[sl] = chans["valid"]
            cover[sl] += 1
        if (cover != 1).any():
            raise RuntimeError(f"level {level}: the tiles of {rect} do not cover it exactly once")
        return values, valid


DoneResults = Callable[[str], dict[str, tuple[str, int]]]  # Farm.done_results


def assemble_region_bake(bake: dict, job_rows: Sequence[dict], store: BlobStore, zones_root: Path,
                         results_root: Path, done_results: DoneResults) -> dict | Growth:
    """Assemble a region bake into ``results_root/<bake_id>`` (the outputs also go into the
    store), or the :class:`Growth` its supports need first.  ``done_results(key)`` is
    :meth:`bakefarm.queue.machine.Farm.done_results`.  Raises :class:`TileInvalid` for a stored
    tile that cannot be used, like :func:`bakefarm.farm.assemble.assemble_bake`."""
    product = bake["product"]
    zone_files, base = base_input(json.loads(bake["inputs"]))
    if base is None:
        raise RuntimeError("a region bake without its base texture in its inputs")
    region = [float(c) for c in json.loads(bake["region"])]
    zone_dir = materialise(store, zones_root, bake["zone"], zone_files)
    zone, lighting, jobs = plan_bake(zone_dir, bake["tod"], product, bake["quality"], bake["samples"],
                                     max_jobs=None)
    planned = {j["job_id"]: j for j in jobs}
    own = {r["name"]: r for r in job_rows}
    if not set(own) <= set(planned):
        raise RuntimeError("the bake's jobs in the database are not jobs of its zone's plan")
    full_key = inputs_key(zone, lighting, product, quality=bake["quality"], samples=bake["samples"])
    # results of equal job documents: the growth bakes', a whole-zone bake's of the same inputs
    earlier = {**done_results(full_key), **done_results(growth_key(bake["id"]))}
    docs = {jid: to_protocol(j, zone, lighting) for jid, j in planned.items()}
    have = {jid: earlier[h][0] for jid, doc in docs.items()
            if (h := _doc_hash(doc)) in earlier and store.has(earlier[h][0])}
    have.update({name: r["result_sha256"] for name, r in own.items() if r["result_sha256"]})
    fps = footprints_of(zone, product, region)
    first: dict[int, Rect] = {}
    for name in own:  # the first supports are the bake's own tiles
        k, r = int(planned[name]["level"]), job_rect(planned[name])
        first[k] = first[k].union(r) if k in first else r
    if set(first) != set(fps):
        raise RuntimeError(f"the bake has tiles of levels {sorted(first)}, its product has levels {sorted(fps)}")
    sizes = {k: zone.level_size(k) for k in fps}
    out = results_root / bake["id"]
    work = assembly_dir(results_root, bake["id"])
    shutil.rmtree(work, ignore_errors=True)
    try:
        (work / "tiles").mkdir(parents=True)
        tiles = _Tiles(store, work / "tiles", product, jobs, have, set(own))
        res = resolve_support(product, sizes, zone.bake.tile_size, fps, first, tiles.load,
                              zone.bake.min_valid_fraction)
        if not res.complete:
            need = [docs[j["job_id"]] for k, rect in sorted(res.missing.items()) for j in tiles.missing(k, rect)]
            return Growth(need, full_key, dict(res.missing))
        base_path = work / "base.exr"
        store.get_file(base["sha256"], base_path)
        base_levels, _, _ = read_texture_levels(base_path)
        n = len(fps)
        levels = [composite(product, base_levels[k], res.fills[k], fps[k]) for k in range(n)]
        preview = {"base_commit": bake["base_commit"], "region": region, "quality": bake["quality"],
                   "base_texture": base["sha256"],
                   "footprint": [{"level": k, **fps[k].to_json()} for k in range(n)]}
        from .region_output import write_region_outputs

        staged = work / "out"
        samples = int(jobs[0]["samples"])
        write_region_outputs(zone, lighting, product, bake["quality"], samples, tiles.attrs.get("baker_version"),
                             levels, base_levels[n:], preview, staged)
        outputs = publish(staged, out, work, store)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"dir": str(out), "outputs": outputs, "note": None,
            "region": {"rounds": res.rounds, "tiles": sum(len(tiles.inside(k, r)) for k, r in res.supports.items())}}
