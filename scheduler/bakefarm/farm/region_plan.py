"""Region bakes, planning: a submitted region and base commit -> the checked-in texture it is
composited onto, the tiles to bake, and the bake's key (docs/farm.md, "Region bakes").

:func:`plan_region` is called by :func:`bakefarm.farm.submit.prepare` for a :class:`BakeSpec`
with a ``region``.  It checks the region lies inside the zone, finds ``base_commit`` in the
repository the farm watches (:class:`bakefarm.vcs.repo.AssetRepo`: fetched once when it does
not have it yet), reads the product's checked-in texture from that commit's tree
(``baked/<zone>/<tod>/irradiance.exr``, ``baked/<zone>/ao.exr``, ``baked/<zone>/height.exr``),
checks it describes the zone's layout, and puts its bytes into the blob store: the assembly
composites onto those bytes (:mod:`bakefarm.farm.region_assemble`), so a later push cannot
change a bake in flight.  Every error is a :class:`ZoneInputError` naming ``region`` or
``base_commit`` and saying what to do.

The jobs are the whole-zone plan's jobs whose tiles lie in the first support of every level
(:func:`bakefarm.farm.region.support`): the same job documents as a full bake's, so a full
bake's results serve a region bake and the other way round.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..plan import levels_for
from ..store import BlobStore
from ..texture import TEXTURE_CHANNELS, TEXTURE_NAMES, TextureError, read_texture_levels
from ..zones import Lighting, Zone
from .region import ENGINE_PAD, SUPPORT_MARGIN, Rect, footprint, region_problem, support
from .submit import ZoneInputError

if TYPE_CHECKING:
    from ..vcs.repo import AssetRepo

__all__ = ["BASE_INPUT_PREFIX", "REGION_KEY_SCHEMA", "WHOLE_ZONE", "RegionPlan", "base_texture_path",
           "footprints_of", "job_rect", "region_key", "plan_region", "check_base_texture", "read_texture_bytes",
           "base_input"]

#: the base texture's entry in a region bake's stored inputs (a zone file's path never starts with "@")
BASE_INPUT_PREFIX = "@base/"
REGION_KEY_SCHEMA = "bakefarm.region-bake/1"
WHOLE_ZONE = "preview the whole zone (no --region)"


@dataclass(frozen=True)
class RegionPlan:
    region: tuple[float, float, float, float]
    base_commit: str
    base_texture: dict  # {"path": "@base/<texture>", "sha256": ...}: an input of the bake
    base_path: str  # where it is in the repository
    full_key: str  # the inputs key of the whole-zone bake of the same inputs: its results are ours
    footprints: dict[int, Rect]
    supports: dict[int, Rect]


def base_texture_path(baked_dir: str, zone: str, tod: str | None, product: str) -> str:
    """The checked-in texture of a product (docs/vcs.md's layout; bakefarm.vcs.changes.ProductKey)."""
    folder = f"{baked_dir}/{zone}/{tod}" if product == "irradiance" else f"{baked_dir}/{zone}"
    return f"{folder}/{TEXTURE_NAMES[product]}"


def footprints_of(zone: Zone, product: str, region: Sequence[float]) -> dict[int, Rect]:
    """The footprint of ``region`` on every level the product is baked at."""
    b = zone.bounds
    return {k: footprint((b.x0, b.z0, b.x1, b.z1), zone.level_size(k), region) for k in levels_for(zone, product)}


def job_rect(job: dict) -> Rect:
    t = job["tile"]
    return Rect(int(t["x"]), int(t["y"]), int(t["x"]) + int(t["width"]), int(t["y"]) + int(t["height"]))


def region_key(full_key: str, region: Sequence[float], base_commit: str, base_sha256: str) -> str:
    """A region bake's key: what its bytes depend on -- the whole-zone inputs key, the region,
    the base commit and the base texture's bytes, and the footprint's engine pad.  Never equal
    to a whole-zone key (that is a sha256 of another document)."""
    doc = {"schema": REGION_KEY_SCHEMA, "inputs_key": full_key, "region": [float(c) for c in region],
           "base_commit": base_commit, "base_texture": base_sha256, "engine_pad": ENGINE_PAD}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _read_base(repo: AssetRepo | None, commit: str, path: str) -> bytes:
    from ..vcs.repo import RepoError

    if repo is None:
        raise ZoneInputError("this farm watches no asset repository, so it has no checked-in bake to "
                             f"composite a region onto: {WHOLE_ZONE}", "base_commit")
    if not repo.has(commit):
        try:  # pushed since the last poll: one fetch before saying no
            repo.fetch()
        except RepoError:
            pass
    if not repo.has(commit):
        raise ZoneInputError(f"the farm has never seen commit {commit}: push it first, or {WHOLE_ZONE}",
                             "base_commit")
    data = repo.read(repo.tree_of(commit), path)
    if data is None:
        raise ZoneInputError(f"commit {commit[:12]} has no checked-in {path}: nothing to composite a region "
                             f"onto; {WHOLE_ZONE}", "base_commit")
    from ..vcs.lfs import LfsError, for_repo

    try:  # a texture checked in through Git LFS is a pointer in the tree
        return for_repo(repo).smudge(data, path)
    except LfsError as e:
        raise ZoneInputError(f"commit {commit[:12]}: {e}", "base_commit") from None


def check_base_texture(desc: dict, levels: Sequence[np.ndarray], channels: Sequence[str], zone: Zone,
                       product: str, tod: str | None) -> str | None:
    """Why a checked-in texture cannot take a region of this zone's bake, or None."""
    want_n = 1 if product == "height" else zone.num_levels
    have = {"zone": desc.get("zone"), "product": desc.get("product"), "resolution": desc.get("resolution"),
            "bounds": desc.get("bounds"), "levels": None if product == "height" else desc.get("levels"),
            "tod": desc.get("tod") if product == "irradiance" else None}
    want = {"zone": zone.name, "product": product, "resolution": zone.resolution, "bounds": zone.bounds.to_job(),
            "levels": None if product == "height" else [float(h) for h in zone.levels],
            "tod": tod if product == "irradiance" else None}
    for k in ("zone", "product", "resolution", "tod"):
        if have[k] != want[k]:
            return f"it is of {k} {have[k]!r}, the zone's bake is of {want[k]!r}"
    if {k: float(v) for k, v in (have["bounds"] or {}).items()} != want["bounds"]:
        return f"it covers bounds {have['bounds']}, the zone now has {want['bounds']}"
    if have["levels"] is not None and ([float(np.float32(h)) for h in have["levels"]]
                                       != [float(np.float32(h)) for h in want["levels"]]):
        return f"its level heights are {have['levels']} m, the zone's are now {want['levels']} m"
    if list(channels) != list(TEXTURE_CHANNELS[product]):
        return f"it has channels {', '.join(channels)}, a {product} texture has {', '.join(TEXTURE_CHANNELS[product])}"
    chain = 1 if product == "height" else zone.resolution.bit_length()
    sizes = [lv.shape[0] for lv in levels]
    if len(levels) != chain or sizes != [max(1, zone.resolution >> k) for k in range(chain)]:
        return f"it has {len(levels)} mip levels of {sizes} texels, a {product} texture of the zone has {chain}"
    if int(desc.get("num_levels") or 0) != want_n:
        return f"it has {desc.get('num_levels')} levels, the zone's bake has {want_n}"
    return None


def read_texture_bytes(data: bytes) -> tuple[dict, list[np.ndarray], list[str]]:
    """(description, every mip level, channel names) of a texture given as bytes."""
    fd, tmp = tempfile.mkstemp(suffix=".exr", prefix=".base-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        levels, desc, names = read_texture_levels(tmp)
    finally:
        os.unlink(tmp)
    return desc, levels, names


def plan_region(store: BlobStore, repo: AssetRepo | None, spec, zone: Zone, lighting: Lighting | None,
                docs: list[dict], full_key: str) -> tuple[RegionPlan, list[dict], str]:
    """(plan, the support's job documents, the bake's key) of a region bake of ``spec``
    (a :class:`bakefarm.farm.submit.BakeSpec` with a region); ``docs`` is the whole-zone plan."""
    if spec.base_commit is None:
        raise ZoneInputError("a region bake needs base_commit: the commit whose checked-in bake the region is "
                             "composited onto", "base_commit")
    region = tuple(float(c) for c in spec.region)
    if len(region) != 4:
        raise ZoneInputError(f"region needs 4 numbers x0,z0,x1,z1, got {len(region)}", "region")
    b = zone.bounds
    why = region_problem(zone.name, (b.x0, b.z0, b.x1, b.z1), region)
    if why is not None:
        raise ZoneInputError(why, "region")
    commit = spec.base_commit
    baked_dir = repo.config.baked_dir if repo is not None else "baked"
    path = base_texture_path(baked_dir, zone.name, spec.time_of_day, spec.product)
    data = _read_base(repo, commit, path)
    try:
        desc, levels, channels = read_texture_bytes(data)
    except TextureError as e:
        raise ZoneInputError(f"{path} at {commit[:12]} is not a bakefarm texture ({e}); {WHOLE_ZONE}",
                             "base_commit") from None
    why = check_base_texture(desc, levels, channels, zone, spec.product, spec.time_of_day)
    if why is not None:
        raise ZoneInputError(f"{path} at {commit[:12]} cannot take a region of zone {zone.name}'s bake: {why}; "
                             f"{WHOLE_ZONE}", "base_commit")
    sha = store.put_bytes(data)
    fps = footprints_of(zone, spec.product, region)
    supports = {k: support(fp, zone.level_size(k), zone.bake.tile_size, SUPPORT_MARGIN) for k, fp in fps.items()}
    chosen = [d for d in docs if supports[int(d["level"])].contains(job_rect(d))]
    plan = RegionPlan(region, commit, {"path": BASE_INPUT_PREFIX + TEXTURE_NAMES[spec.product], "sha256": sha},
                      path, full_key, fps, supports)
    return plan, chosen, region_key(full_key, region, commit, sha)


def base_input(files: Sequence[dict]) -> tuple[list[dict], dict | None]:
    """A region bake's stored inputs -> (the zone's files, the base texture's entry or None)."""
    zone_files = [f for f in files if not f["path"].startswith(BASE_INPUT_PREFIX)]
    base = next((f for f in files if f["path"].startswith(BASE_INPUT_PREFIX)), None)
    return zone_files, base
