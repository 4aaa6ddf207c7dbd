"""Server-side zone work: materialise a submitted zone from its blobs, plan its jobs in the
protocol's form (inputs by content hash), and assemble a finished bake.

A submitted zone is only a list of (relative path, sha256).  The server lays those blobs
out under ``<data>/zones/<hash of the list>/<zone>/`` and validates the zone itself with
:mod:`bakefarm.zones` -- it never trusts the client's checks -- then plans with
:func:`bakefarm.plan.plan_jobs` and, when every job is done, stitches and fills with
:func:`bakefarm.bake.write_outputs`, exactly as ``bakefarm bake`` does.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Sequence

from bakefarm import __version__ as BAKEFARM_VERSION
from bakefarm.plan import plan_jobs
from bakefarm.store import BlobStore
from bakefarm.zones import MAX_JOBS_PER_BAKE, Lighting, Zone, load_lighting, load_zone

__all__ = ["ZoneInputError", "files_hash", "materialise", "plan_bake", "to_protocol", "bake_key",
           "assemble_bake", "BAKE_KEY_SCHEMA", "TileInvalid", "assembly_dir", "clean_stale_assemblies",
           "disk_trouble"]

BAKE_KEY_SCHEMA = "bakefarm.bake-key/1"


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


def plan_bake(zone_dir: Path, tod: str | None, product: str, quality: str, samples: int | None,
              max_jobs: int | None = MAX_JOBS_PER_BAKE) -> tuple[Zone, Lighting | None, list[dict]]:
    """Validate and plan (AssetError / ValueError on bad input).  A zone whose tile size and
    resolution make more than ``max_jobs`` jobs is refused (AssetError naming
    ``bake.tile_size``) before any job is built; None: no bound (assembly of an accepted bake)."""
    zone = load_zone(zone_dir, max_jobs=max_jobs if max_jobs is not None else 1 << 62)
    lighting = None
    if product == "irradiance":
        if not tod:
            raise ZoneInputError("the irradiance product needs a time of day", "tod")
        lighting = load_lighting(zone, tod)
    if quality not in dict(zone.quality):
        raise ZoneInputError(f"unknown quality {quality!r} (zone has {', '.join(dict(zone.quality))})", "quality")
    jobs = plan_jobs(zone, lighting, (product,), quality, samples=samples, max_jobs=max_jobs)
    return zone, lighting, jobs


def _plain(name: str, what: str) -> str:
    if "/" in name or "\\" in name or name in ("", ".", ".."):
        raise ZoneInputError(f"{what} {name!r}: the farm needs every file a geometry file references "
                             "beside it (a plain file name)", "files")
    return name


def to_protocol(job: dict, zone: Zone, lighting: Lighting | None) -> dict:
    """The leased form of a planned job: geometry and sky map by (name, sha256)."""
    from bakefarm.zones import sha256_file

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


def bake_key(zone: Zone, lighting: Lighting | None, product: str, quality: str, samples: int | None,
             jobs: Sequence[dict]) -> str:
    """Content hash of everything the bake's output depends on (inputs, settings, the jobs)."""
    files = zone.input_files() + (lighting.input_files() if lighting is not None else [])
    from bakefarm.zones import sha256_file

    inputs = {Path(f).resolve().relative_to(zone.root.resolve()).as_posix(): sha256_file(f) for f in files}
    doc = {"schema": BAKE_KEY_SCHEMA, "product": product, "quality": quality, "samples": samples,
           "tod": lighting.name if lighting is not None else None, "inputs": inputs,
           "jobs": hashlib.sha256(json.dumps([{k: v for k, v in j.items() if k != "zone"} for j in jobs],
                                             sort_keys=True).encode()).hexdigest(),
           "scheduler": BAKEFARM_VERSION}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


class TileInvalid(Exception):
    """A done job's stored result cannot be assembled (corrupt in the store, or refused by the
    verifier): that job must be baked again."""

    def __init__(self, job_name: str, message: str, *, corrupt_blob: str | None = None):
        super().__init__(f"{job_name}: {message}")
        self.job_name = job_name
        self.corrupt_blob = corrupt_blob


ASSEMBLING_PREFIX = ".assembling-"


def assembly_dir(results_root: Path, bake_id: str) -> Path:
    """The work folder of one assembly run: ``.assembling-<bake>-<pid>`` beside the outputs,
    on their file system (so the final move is a rename)."""
    return results_root / f"{ASSEMBLING_PREFIX}{bake_id}-{os.getpid()}"


def clean_stale_assemblies(results_root: Path) -> list[Path]:
    """Remove the work folders of assemblies whose process is gone (killed mid-assembly);
    returns what was removed."""
    removed = []
    if not results_root.is_dir():
        return removed
    for p in results_root.iterdir():
        if not p.name.startswith(ASSEMBLING_PREFIX) or not p.is_dir():
            if p.name.startswith(".") and p.name.endswith(".tmp") and p.is_dir():  # the old layout
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
            continue
        pid = p.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def disk_trouble(results_root: Path, store: BlobStore, need_bytes: int) -> str | None:
    """Why assembly cannot write now, or None: the results folder read-only or with less
    than ``need_bytes`` free, or the store refusing a write."""
    from bakefarm.store import StoreUnavailable

    try:
        results_root.mkdir(parents=True, exist_ok=True)
        vfs = os.statvfs(results_root)
        if vfs.f_flag & os.ST_RDONLY:
            return f"results folder read-only: {results_root}"
        free = vfs.f_bavail * vfs.f_frsize
        if free < need_bytes:
            return f"results folder full: {results_root} ({free} bytes free, about {need_bytes} needed)"
        fd, probe = tempfile.mkstemp(dir=results_root, prefix=".probe-")
        try:
            os.write(fd, b"probe")
            os.fsync(fd)
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as e:
        return f"results folder not writable: {results_root} ({e.strerror or e})"
    try:
        store.probe()
    except StoreUnavailable as e:
        return str(e)
    return None


def assemble_bake(bake: dict, job_rows: Sequence[dict], store: BlobStore, zones_root: Path,
                  results_root: Path) -> dict:
    """Stitch, fill and (when bakefarm.texture exists) assemble a finished bake into
    ``results_root/<bake_id>``; every output also goes into the blob store.

    Everything is written in :func:`assembly_dir` and renamed into place at the end, so the
    outputs appear whole or not at all, and a killed run leaves only a folder that
    :func:`clean_stale_assemblies` recognises.  A stored tile that cannot be used raises
    :class:`TileInvalid` naming its job; a full or read-only disk raises OSError /
    :class:`bakefarm.store.StoreUnavailable`."""
    from bakefarm.bake import write_outputs
    from bakefarm.store import BlobHashMismatch, BlobNotFound

    from .verify import ResultInvalid, verify_result_file

    files = json.loads(bake["inputs"])
    zone_dir = materialise(store, zones_root, bake["zone"], files)
    zone, lighting, jobs = plan_bake(zone_dir, bake["tod"], bake["product"], bake["quality"], bake["samples"],
                                     max_jobs=None)
    by_name = {r["name"]: r for r in job_rows}
    if sorted(by_name) != sorted(j["job_id"] for j in jobs):
        raise RuntimeError("the planned jobs differ from the bake's jobs in the database")
    out = results_root / bake["id"]
    work = assembly_dir(results_root, bake["id"])
    shutil.rmtree(work, ignore_errors=True)
    try:
        tiles = work / "tiles"
        tiles.mkdir(parents=True)
        for j in jobs:
            row = by_name[j["job_id"]]
            sha = row["result_sha256"]
            if not sha:
                raise TileInvalid(j["job_id"], "has no result")
            tile = tiles / f"{j['job_id']}.exr"
            try:
                store.get_file(sha, tile)
            except BlobHashMismatch as e:
                raise TileInvalid(j["job_id"], str(e), corrupt_blob=sha) from None
            except BlobNotFound:
                raise TileInvalid(j["job_id"], f"result {sha} is not in the store") from None
            try:
                verify_result_file(tile, product=row["product"], width=row["tile_w"], height=row["tile_h"],
                                   job_id=j["job_id"])
            except ResultInvalid as e:
                raise TileInvalid(j["job_id"], f"result {sha}: {e}") from None
        staged = work / "out"
        res = write_outputs(zone, lighting, (bake["product"],), bake["quality"], jobs, tiles, staged)
        texture_note = None
        try:
            from bakefarm import texture  # mip-packed textures (docs/texture-format.md)
        except ImportError:
            texture = None
            texture_note = "bakefarm.texture not available: slices only"
        if texture is not None and not getattr(res, "textures", None):  # write_outputs did not assemble
            try:
                texture.assemble(staged, staged, products=[bake["product"]], previews=False)
            except TypeError:
                texture.assemble(staged, staged)
        outputs = []
        for p in sorted(q for q in staged.rglob("*") if q.is_file()):
            sha = store.put_file(p)
            outputs.append({"path": p.relative_to(staged).as_posix(), "sha256": sha, "size": p.stat().st_size})
        if out.exists():  # an earlier assembly of this bake: moved aside, then replaced by a rename
            os.replace(out, work / "previous")
        os.replace(staged, out)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"dir": str(out), "outputs": outputs, "note": texture_note}
