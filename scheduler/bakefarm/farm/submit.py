"""Submit: zone inputs -> plan -> jobs in the queue.  The one submit of the farm, used by the
API (``POST /bakes``, so ``bakefarm submit``) and by the repository watcher (bakefarm.vcs).

A submitted zone is only a list of (relative path, sha256) whose blobs are in the store.
:func:`materialise` lays them out under ``<zones>/<hash of zone and list>/<zone>/``, the zone is
validated here with :mod:`bakefarm.zones` -- the farm never trusts the client's checks -- and
planned with :func:`bakefarm.plan.plan_jobs` into protocol job documents (inputs by content
hash, :func:`to_protocol`).  The bake's key is the one inputs key
(:func:`bakefarm.farm.inputs.inputs_key`): a bake whose key has a bake that is not failed or
cancelled is that bake (deduplicated); a new bake takes over the results of done jobs of
earlier bakes with that key whose job documents are the same (a resubmit after a failure).
A spec with a ``region`` is a region bake: only the tiles the region needs, composited onto
the checked-in texture of ``base_commit`` (:mod:`bakefarm.farm.region_plan`, docs/farm.md).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..plan import plan_jobs
from ..store import BlobStore
from ..zones import MAX_JOBS_PER_BAKE, Lighting, Zone, load_lighting, load_zone
from .inputs import inputs_key
from .tiling import Fleet, choose_tile_size, order_jobs

if TYPE_CHECKING:
    from ..queue.machine import Farm
    from ..vcs.repo import AssetRepo
    from .region_plan import RegionPlan

__all__ = ["ZoneInputError", "files_hash", "materialise", "plan_bake", "to_protocol", "BakeSpec",
           "PreparedBake", "Submitted", "prepare", "enqueue", "submit"]


class ZoneInputError(Exception):
    def __init__(self, message: str, field: str):
        super().__init__(message)
        self.field = field


def files_hash(files: Sequence[dict]) -> str:
    h = hashlib.sha256()
    for f in sorted(files, key=lambda f: f["path"]):
        h.update(f["path"].encode() + b"\0" + f["sha256"].encode() + b"\n")
    return h.hexdigest()


def materialise(store: BlobStore, zones_root: Path, zone: str, files: Sequence[dict]) -> Path:
    """The zone folder for these files (made once; later calls reuse it)."""
    seen: set[str] = set()
    for i, f in enumerate(files):
        if f["path"] in seen:
            raise ZoneInputError(f"{f['path']} is listed twice", f"files[{i}].path")
        seen.add(f["path"])
    # the zone's name is part of the folder's key: two zones with identical files are two folders
    key = hashlib.sha256(f"{zone}\0{files_hash(files)}".encode()).hexdigest()
    final = zones_root / key / zone
    if (final.parent / ".complete").is_file():
        return final
    missing = store.missing(f["sha256"] for f in files)
    if missing:
        i = next(i for i, f in enumerate(files) if f["sha256"] == missing[0])
        raise ZoneInputError(f"blob {missing[0]} ({files[i]['path']}) is not in the store: upload it first "
                             f"({len(missing)} missing)", f"files[{i}].sha256")
    zones_root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=zones_root, prefix=f".{key[:12]}."))
    try:
        for f in files:
            # paths were checked to be relative plain names (schemas.InputFile); check again
            dest = (tmp / zone / f["path"]).resolve()
            if not str(dest).startswith(str((tmp / zone).resolve()) + os.sep):
                raise ZoneInputError(f"{f['path']}: outside the zone folder", "files")
            store.get_file(f["sha256"], dest)
        (tmp / ".complete").write_text(json.dumps(sorted(files, key=lambda f: f["path"])))
        try:
            os.rename(tmp, zones_root / key)
        except OSError:  # made concurrently: keep the other one
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def _load(zone_dir: Path, tod: str | None, product: str, quality: str,
          max_jobs: int | None) -> tuple[Zone, Lighting | None]:
    zone = load_zone(zone_dir, max_jobs=max_jobs if max_jobs is not None else 1 << 62)
    lighting = None
    if product == "irradiance":
        if not tod:
            raise ZoneInputError("the irradiance product needs a time of day", "tod")
        lighting = load_lighting(zone, tod)
    if quality not in dict(zone.quality):
        raise ZoneInputError(f"unknown quality {quality!r} (zone has {', '.join(dict(zone.quality))})", "quality")
    return zone, lighting


def _cut_at(zone: Zone, tile_size: int | None) -> Zone:
    """The zone with its jobs cut at ``tile_size`` (the farm's tiling, bakefarm.farm.tiling)."""
    if tile_size is None or tile_size == zone.bake.tile_size:
        return zone
    return dataclasses.replace(zone, bake=dataclasses.replace(zone.bake, tile_size=int(tile_size)))


def plan_bake(zone_dir: Path, tod: str | None, product: str, quality: str, samples: int | None,
              max_jobs: int | None = MAX_JOBS_PER_BAKE,
              tile_size: int | None = None) -> tuple[Zone, Lighting | None, list[dict]]:
    """Validate and plan (AssetError / ValueError on bad input).  A zone whose tile size and
    resolution make more than ``max_jobs`` jobs is refused (AssetError naming
    ``bake.tile_size``) before any job is built; None: no bound (assembly of an accepted bake).
    ``tile_size``: the size the farm cut the bake's jobs at (bakefarm.farm.tiling), None: the
    zone's ``bake.tile_size``; the zone returned carries it."""
    zone, lighting = _load(zone_dir, tod, product, quality, max_jobs)
    zone = _cut_at(zone, tile_size)
    jobs = plan_jobs(zone, lighting, (product,), quality, samples=samples, max_jobs=max_jobs)
    return zone, lighting, jobs


def _plain(name: str, what: str) -> str:
    if "/" in name or "\\" in name or name in ("", ".", ".."):
        raise ZoneInputError(f"{what} {name!r}: the farm needs every file a geometry file references "
                             "beside it (a plain file name)", "files")
    return name


def to_protocol(job: dict, zone: Zone, lighting: Lighting | None) -> dict:
    """The leased form of a planned job: geometry and sky map by (name, sha256)."""
    from ..zones import sha256_file

    doc = json.loads(json.dumps(job))
    geometry = []
    names: set[str] = set()
    for g in zone.geometry:
        entry: dict[str, Any] = {"name": _plain(g.path.name, "geometry file"), "sha256": g.sha256}
        res = []
        for d in g.deps:
            rel = os.path.relpath(d, g.path.parent)
            res.append({"name": _plain(rel, f"{g.rel} references"), "sha256": sha256_file(d)})
        if res:
            entry["resources"] = res
        for n in [entry["name"]] + [r["name"] for r in res]:
            if n in names:
                raise ZoneInputError(f"two files of the zone are named {n!r}: the farm lays them out "
                                     "in one folder", "files")
            names.add(n)
        geometry.append(entry)
    doc["zone"]["geometry"] = geometry
    sky = doc.get("lighting", {}).get("sky") if doc.get("lighting") else None
    if sky and sky.get("type") == "envmap" and lighting is not None and lighting.sky.path is not None:
        sky.pop("path", None)
        sky["name"] = _plain(lighting.sky.path.name, "sky map")
        sky["sha256"] = lighting.sky.sha256 or sha256_file(lighting.sky.path)
    return doc


@dataclass(frozen=True)
class BakeSpec:
    """What to bake: one product of a zone given as files in the blob store."""

    zone: str
    product: str
    files: Sequence[dict]  # [{"path": relative POSIX path, "sha256": ...}, ...]
    tod: str | None = None  # irradiance only (ignored for the other products)
    quality: str = "preview"
    samples: int | None = None  # override of the quality's samples
    source: str = "artist"  # "artist" | "commit"
    source_ref: str = ""
    priority: int | None = None
    force: bool = False  # a new bake from scratch even if the inputs key has one
    baker: str | None = None  # the baker version in the key (default: the package version)
    region: tuple[float, float, float, float] | None = None  # x0, z0, x1, z1 (m); None: the whole zone
    base_commit: str | None = None  # the commit whose checked-in bake a region bake composites onto
    submitted_by: str | None = None  # the artist token's name; None: a commit or the shared submit token

    @property
    def time_of_day(self) -> str | None:
        return self.tod if self.product == "irradiance" else None


@dataclass(frozen=True)
class PreparedBake:
    spec: BakeSpec
    key: str  # the inputs key (a region bake: bakefarm.farm.region_plan.region_key)
    jobs: list[dict]  # protocol job documents, in order
    region: RegionPlan | None = None  # a region bake: its base texture, footprints and first supports


@dataclass(frozen=True)
class Submitted:
    bake_id: str
    key: str
    deduplicated: bool  # an existing bake of the same inputs key
    reused: int = 0  # jobs done from an earlier bake's results (kick the assembler when > 0)
    jobs: int = 0


def prepare(store: BlobStore, zones_root: Path, spec: BakeSpec,
            max_jobs: int | None = MAX_JOBS_PER_BAKE, *, repo: AssetRepo | None = None,
            fleet: Fleet | None = None) -> PreparedBake:
    """Materialise, validate, plan and key (ZoneInputError / AssetError / ValueError on bad
    input; ``max_jobs`` bounds the job count before the list is built).  No database access.

    A whole-zone bake is cut at the tile size :func:`bakefarm.farm.tiling.choose_tile_size`
    picks for ``fleet`` (the workers online, :func:`bakefarm.farm.tiling.fleet_of`; None: the
    zone's ``bake.tile_size``) and its jobs are listed longest first (the queue's order).
    A spec with a ``region`` is a region bake (bakefarm.farm.region_plan): ``repo`` is the
    asset repository the farm watches, where ``base_commit``'s checked-in texture is read; it
    keeps the zone's tile size (its supports are cut on that grid)."""
    files = [{"path": f["path"], "sha256": f["sha256"]} for f in spec.files]
    zone_dir = materialise(store, zones_root, spec.zone, files)
    zone, lighting = _load(zone_dir, spec.time_of_day, spec.product, spec.quality, max_jobs)
    if spec.region is None:
        samples = zone.samples(spec.quality) if spec.samples is None else int(spec.samples)
        zone = _cut_at(zone, choose_tile_size(zone, spec.product, samples, fleet, max_jobs))
    jobs = plan_jobs(zone, lighting, (spec.product,), spec.quality, samples=spec.samples, max_jobs=max_jobs)
    docs = [to_protocol(j, zone, lighting) for j in jobs]
    key = inputs_key(zone, lighting, spec.product, quality=spec.quality, samples=spec.samples, baker=spec.baker)
    if spec.region is None:
        return PreparedBake(spec, key, order_jobs(docs))
    from .region_plan import plan_region  # it uses this module's ZoneInputError

    plan, chosen, region_key = plan_region(store, repo, spec, zone, lighting, docs, key)
    return PreparedBake(spec, region_key, chosen, plan)


def enqueue(farm: Farm, store: BlobStore, prepared: PreparedBake) -> Submitted:
    """The database half of a submit: dedupe by key, create the bake, adopt earlier results
    (a region bake also those of a whole-zone bake of the same inputs: the same job documents)."""
    spec = prepared.spec
    if not spec.force:
        existing = farm.find_bake(prepared.key)
        if existing is not None:
            return Submitted(existing["id"], prepared.key, True, 0, int(existing["job_count"]))
    inputs = [{"path": f["path"], "sha256": f["sha256"]} for f in spec.files]
    if prepared.region is not None:  # the checked-in texture it composites onto is an input too
        inputs.append(dict(prepared.region.base_texture))
    bake_id = farm.create_bake(zone=spec.zone, tod=spec.time_of_day, product=spec.product, quality=spec.quality,
                               source=spec.source, source_ref=spec.source_ref, priority=spec.priority,
                               samples=spec.samples, jobs=prepared.jobs, key=prepared.key, inputs=inputs,
                               submitted_by=spec.submitted_by, region=spec.region, base_commit=spec.base_commit)
    reused = 0
    if not spec.force:
        # a resubmit of a bake whose jobs were done (it failed, or was cancelled, later): equal
        # job documents bake equal bytes, so their stored results are this bake's results
        earlier = farm.done_results(prepared.key)
        if prepared.region is not None:
            earlier = {**farm.done_results(prepared.region.full_key), **earlier}
        earlier = {doc: r for doc, r in earlier.items() if store.has(r[0])}
        reused = farm.adopt_results(bake_id, earlier) if earlier else 0
    return Submitted(bake_id, prepared.key, False, reused, len(prepared.jobs))


def submit(farm: Farm, store: BlobStore, zones_root: Path, spec: BakeSpec,
           max_jobs: int | None = MAX_JOBS_PER_BAKE, *, repo: AssetRepo | None = None,
           fleet: Fleet | None = None) -> Submitted:
    """:func:`prepare` then :func:`enqueue` (the API runs the two on different threads)."""
    return enqueue(farm, store, prepare(store, zones_root, spec, max_jobs, repo=repo, fleet=fleet))

