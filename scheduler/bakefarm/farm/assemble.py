"""Assemble: a bake's done slice jobs -> stitched, filled slices and textures -> its outputs.

:func:`assemble_bake` re-plans the bake from its stored inputs, checks every stored tile
(:mod:`bakefarm.farm.verify`), stitches and fills with :func:`bakefarm.bake.write_outputs`
exactly as ``bakefarm bake`` does, and puts every output into the blob store.
:class:`Assembler` is the scheduler's one assembly thread over a :class:`bakefarm.queue.machine.Farm`.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ..states import ACTIVE_BAKE_STATES, BakeState
from ..store import BlobStore
from .submit import materialise, plan_bake
from .tiling import planned_tile_size

if TYPE_CHECKING:
    from ..queue.machine import Farm
    from .stream import BakeStream

__all__ = ["TileInvalid", "assembly_dir", "clean_stale_assemblies", "disk_trouble", "fetch_tile", "publish",
           "assemble_bake", "Assembler"]

log = logging.getLogger("bakefarm.farm")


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
    from ..store import StoreUnavailable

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


def fetch_tile(store: BlobStore, job_id: str, sha: str | None, product: str, width: int, height: int,
               dest: Path) -> Path:
    """One done job's stored result into ``dest``, checked again (:mod:`bakefarm.farm.verify`);
    :class:`TileInvalid` naming the job when it cannot be used."""
    from ..store import BlobHashMismatch, BlobNotFound
    from .verify import ResultInvalid, verify_result_file

    if not sha:
        raise TileInvalid(job_id, "has no result")
    try:
        store.get_file(sha, dest)
    except BlobHashMismatch as e:
        raise TileInvalid(job_id, str(e), corrupt_blob=sha) from None
    except BlobNotFound:
        raise TileInvalid(job_id, f"result {sha} is not in the store") from None
    try:
        verify_result_file(dest, product=product, width=width, height=height, job_id=job_id)
    except ResultInvalid as e:
        raise TileInvalid(job_id, f"result {sha}: {e}") from None
    return dest


def check_stored(store: BlobStore, job_id: str, sha: str) -> None:
    """The stored copy of a result fetched and checked earlier still hashes to ``sha`` (disk rot
    after the fetch is caught as a fetch would catch it): :class:`TileInvalid` otherwise."""
    import hashlib

    from ..store import BlobNotFound

    h = hashlib.sha256()
    try:
        for block in store.iter_chunks(sha):
            h.update(block)
    except BlobNotFound:
        raise TileInvalid(job_id, f"result {sha} is not in the store") from None
    if h.hexdigest() != sha:
        raise TileInvalid(job_id, f"blob {sha} is corrupt in the store (hashes to {h.hexdigest()})",
                          corrupt_blob=sha)


def publish(staged: Path, out: Path, work: Path, store: BlobStore,
            stored: dict[Path, tuple[str, int, int]] | None = None, hand_off: set[str] = frozenset()) -> list[dict]:
    """Every file of ``staged`` into the store, then ``staged`` renamed to ``out`` (an earlier
    assembly's folder moved aside into ``work`` first): the outputs appear whole or not at all.
    ``stored``: files put into the store earlier (path -> sha256, size, mtime_ns then); those
    not written since are not hashed again.  ``hand_off``: paths (relative to ``staged``) whose
    bytes also stay in memory for this process's check-in (:mod:`bakefarm.farm.handoff`)."""
    from .handoff import HANDOFF

    outputs = []
    stored = stored or {}
    for p in sorted(q for q in staged.rglob("*") if q.is_file()):
        stat = p.stat()
        known = stored.get(p)
        rel = p.relative_to(staged).as_posix()
        if known is not None and known[1:] == (stat.st_size, stat.st_mtime_ns) and store.has(known[0]):
            sha = known[0]
        elif rel in hand_off:
            data = p.read_bytes()
            sha = store.put_bytes(data)
            HANDOFF.keep(sha, data)
        else:
            sha = store.put_file(p)
        outputs.append({"path": p.relative_to(staged).as_posix(), "sha256": sha, "size": stat.st_size})
    if out.exists():  # an earlier assembly of this bake: moved aside, then replaced by a rename
        os.replace(out, work / "previous")
    os.replace(staged, out)
    return outputs


def assemble_bake(bake: dict, job_rows: Sequence[dict], store: BlobStore, zones_root: Path,
                  results_root: Path, stream: BakeStream | None = None) -> dict:
    """Stitch, fill and (when bakefarm.texture exists) assemble a finished bake into
    ``results_root/<bake_id>``; every output also goes into the blob store.

    Everything is written in :func:`assembly_dir` and renamed into place at the end, so the
    outputs appear whole or not at all, and a killed run leaves only a folder that
    :func:`clean_stale_assemblies` recognises.  A stored tile that cannot be used raises
    :class:`TileInvalid` naming its job; a full or read-only disk raises OSError /
    :class:`bakefarm.store.StoreUnavailable`.  (A region bake: :mod:`.region_assemble`.)

    ``stream`` is what :class:`~bakefarm.farm.stream.Streamer` prepared while the bake ran (its
    plan, the tiles it fetched, the levels it stitched and filled, in this same folder): the
    levels whose tiles are still the jobs' results are taken as they are."""
    from ..bake import write_outputs

    marks = {"assembly_started": time.time()}  # when each step ended (UNIX s): the tail's split (bench vcs)
    if stream is not None:
        zone, lighting, jobs = stream.zone, stream.lighting, stream.jobs
    else:
        zone_dir = materialise(store, zones_root, bake["zone"], json.loads(bake["inputs"]))
        zone, lighting, jobs = plan_bake(zone_dir, bake["tod"], bake["product"], bake["quality"], bake["samples"],
                                         max_jobs=None, tile_size=planned_tile_size(job_rows))
    by_name = {r["name"]: r for r in job_rows}
    if sorted(by_name) != sorted(j["job_id"] for j in jobs):
        raise RuntimeError("the planned jobs differ from the bake's jobs in the database")
    out = results_root / bake["id"]
    work = assembly_dir(results_root, bake["id"])
    if stream is None or stream.work != work:
        shutil.rmtree(work, ignore_errors=True)
        stream = None
    try:
        tiles = work / "tiles"
        tiles.mkdir(parents=True, exist_ok=True)
        results = {name: r["result_sha256"] for name, r in by_name.items()}
        prepared = stream.prepared(results) if stream is not None else {}
        done_levels = {k for _, k in prepared}
        for j in jobs:
            row = by_name[j["job_id"]]
            if stream is not None and stream.tiles.get(j["job_id"]) == row["result_sha256"]:
                check_stored(store, j["job_id"], row["result_sha256"])  # fetched and checked while the bake ran
                continue
            if int(j["level"]) in done_levels:  # pragma: no cover - a prepared level's tiles were all fetched
                continue
            fetch_tile(store, j["job_id"], row["result_sha256"], row["product"], row["tile_w"], row["tile_h"],
                       tiles / f"{j['job_id']}.exr")
        marks["tiles_checked"] = time.time()
        staged = work / "out"
        res = write_outputs(zone, lighting, (bake["product"],), bake["quality"], jobs, tiles, staged,
                            prepared=prepared)
        texture_note = None
        try:
            from .. import texture  # mip-packed textures (docs/texture-format.md)
        except ImportError:
            texture = None
            texture_note = "bakefarm.texture not available: slices only"
        if texture is not None and not getattr(res, "textures", None):  # write_outputs did not assemble
            try:
                texture.assemble(staged, staged, products=[bake["product"]], previews=False)
            except TypeError:
                texture.assemble(staged, staged)
        marks["outputs_written"] = time.time()
        product = bake["product"]
        checked_in = {f"previews/{product}_contact.png", f"previews/{product}_section.png"}  # bakefarm.vcs.backend
        if texture is not None:
            checked_in.add(texture.TEXTURE_NAMES[product])
        outputs = publish(staged, out, work, store, stream.stored if stream is not None else None, checked_in)
        marks["published"] = time.time()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"dir": str(out), "outputs": outputs, "note": texture_note, "timings": marks}


def _reference_mode() -> bool:
    """``BAKEFARM_ASSEMBLY=reference``: one bake at a time, nothing streamed, the slices read back
    (the assembly before issue 14: the benchmarks' baseline; the bytes are the same)."""
    return os.environ.get("BAKEFARM_ASSEMBLY") == "reference"


class Assembler:
    """A thread that assembles finished bakes (and, after a restart, the ones left half done),
    ``threads`` bakes at a time (numpy and OpenImageIO work outside the interpreter lock, so the
    products of a zone assemble side by side), with a :class:`~bakefarm.farm.stream.Streamer`
    stitching and filling each level of a bake as its last tile lands.

    A full or read-only disk (results folder or store) does not fail the bake: it stays
    ``assembling`` with a message saying why and when the next try is, and is retried with a
    doubling wait (``retry_s`` .. ``retry_max_s``).  A stored tile that cannot be assembled
    sends its job back to the queue.  At start, the work folders of assemblies killed by an
    earlier run are removed."""

    def __init__(self, farm: Farm, store: BlobStore, zones_root: Path, results_root: Path, *,
                 retry_s: float = 5.0, retry_max_s: float = 300.0, threads: int | None = None,
                 stream: bool | None = None):
        from concurrent.futures import ThreadPoolExecutor

        from .stream import Streamer

        reference = _reference_mode()
        if threads is None:
            threads = 1 if reference else max(2, min(4, os.cpu_count() or 1))
        self.threads = threads
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="bakefarm-assemble")
        self._running: set[str] = set()  # bake ids being assembled in the pool
        self._mu = threading.Lock()  # _running, _retry, _growth: the loop and the pool's threads
        self.streamer = Streamer(farm, store, zones_root, results_root) if (
            not reference if stream is None else stream) else None
        self.farm = farm
        self.store = store
        self.zones_root = Path(zones_root)
        self.results_root = Path(results_root)
        self.retry_s = retry_s
        self.retry_max_s = retry_max_s
        self._kick = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bakefarm-assembler", daemon=True)
        self._retry: dict[str, tuple[float, float]] = {}  # bake id -> (monotonic time of next try, wait)
        self._growth: dict[str, str] = {}  # region bake id -> the growth bake it waits for

    def start(self) -> None:
        for p in clean_stale_assemblies(self.results_root):
            log.warning("removed the work folder of an interrupted assembly",
                        extra={"event": "assembly_cleaned", "path": str(p)})
        inner = self.farm.on_event

        streamer = self.streamer

        def on_event(kind, fields):  # a growth bake ending (bakes the farm does not assemble end done)
            inner(kind, fields)
            if kind in ("bake_done", "bake_failed", "bake_cancelled") and self._growth:
                self.kick()
            if streamer is not None:  # each tile as it lands; a bake that ends is forgotten
                if kind == "done" and fields.get("sha256") and fields.get("bake_id"):
                    streamer.job_done(fields["bake_id"], fields["job_id"], fields["sha256"])
                elif kind in ("bake_failed", "bake_cancelled") and fields.get("bake_id"):
                    streamer.forget(fields["bake_id"])

        self.farm.on_event = on_event
        if streamer is not None:
            streamer.start()
            from ..raster import warm_up

            self._pool.submit(warm_up)  # the previews' colour maps and font, before the first bake needs them
        self._thread.start()
        self.kick()

    def kick(self) -> None:
        self._kick.set()

    def stop(self) -> None:
        self._stop.set()
        self._kick.set()
        self._thread.join(timeout=30)
        self._pool.shutdown(wait=True, cancel_futures=True)
        if self.streamer is not None:
            self.streamer.stop()

    def _timeout(self) -> float:
        with self._mu:
            if not self._retry:
                return 5.0
            return max(0.05, min(5.0, min(t for t, _ in self._retry.values()) - time.monotonic()))

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._kick.wait(timeout=self._timeout())
            self._kick.clear()
            try:
                ids = self.farm.bakes_to_assemble()
            except Exception:  # pragma: no cover - database away: try later
                log.exception("cannot list bakes to assemble", extra={"event": "assembly_error"})
                continue
            with self._mu:
                self._retry = {k: v for k, v in self._retry.items() if k in ids}
            self._drop_growth(ids)
            for bake_id in ids:
                if self._stop.is_set():
                    return
                with self._mu:
                    due = self._retry.get(bake_id)
                    if bake_id in self._running or (due is not None and due[0] > time.monotonic()):
                        continue
                if self._waiting(bake_id):
                    continue
                with self._mu:
                    self._running.add(bake_id)
                self._pool.submit(self._assemble_one, bake_id)

    def _assemble_one(self, bake_id: str) -> None:
        try:
            # listed before another thread finished it: assembling it again would only redo it
            try:
                if self.farm.bake_row(bake_id)["state"] != BakeState.ASSEMBLING:
                    return
            except Exception:  # pragma: no cover - gone or database away: _assemble asks again and reports
                pass
            self._assemble(bake_id)
        finally:
            with self._mu:
                self._running.discard(bake_id)

    # ------------------------------------------------------------------ region bakes' growth
    def _waiting(self, bake_id: str) -> bool:
        """A region bake whose growth bake still runs (nothing to do yet), or whose growth bake
        failed or was cancelled (the region bake fails: its tiles cannot all be baked)."""
        gid = self._growth.get(bake_id)
        if gid is None:
            return False
        try:
            g = self.farm.bake_row(gid)
        except Exception:  # pragma: no cover - gone or database away: assemble, which asks again
            self._growth.pop(bake_id, None)
            return False
        if g["state"] in ACTIVE_BAKE_STATES:
            return True
        self._growth.pop(bake_id, None)
        if g["state"] == BakeState.DONE:
            return False
        try:
            self.farm.finish_assembly(bake_id, None, error=f"its growth bake {gid} (the tiles its region's fill "
                                                           f"needs) {g['state']}: {g['message']}")
        except Exception:  # pragma: no cover
            log.exception("cannot fail a region bake", extra={"event": "assembly_error", "bake_id": bake_id})
        return True

    def _grow(self, bake: dict, growth) -> None:
        """Queue the tiles a region bake's grown supports lack as its growth bake (a bake the
        farm does not assemble, key ``growth_key``, adopting a whole-zone bake's equal jobs) and
        wait for it.  It has no submitter, so it supersedes no artist's bake (bakefarm.queue)."""
        from .region_assemble import GROWTH_REF, growth_key

        farm, bake_id = self.farm, bake["id"]
        key = growth_key(bake_id)
        existing = farm.find_bake(key)
        if existing is not None and existing["state"] in ACTIVE_BAKE_STATES:
            gid = existing["id"]  # queued before a restart
        else:
            gid = farm.create_bake(zone=bake["zone"], tod=bake["tod"], product=bake["product"],
                                   quality=bake["quality"], source=bake["source"], source_ref=GROWTH_REF + bake_id,
                                   priority=bake["priority"], samples=bake["samples"], jobs=growth.jobs, key=key,
                                   inputs=json.loads(bake["inputs"]), assemble=False,
                                   region=json.loads(bake["region"]), base_commit=bake["base_commit"])
            earlier = {h: r for h, r in farm.done_results(growth.full_key).items() if self.store.has(r[0])}
            if earlier:
                farm.adopt_results(gid, earlier)
        self._growth[bake_id] = gid
        message = f"{growth.message}: growth bake {gid}"
        farm.defer_assembly(bake_id, message)
        log.info("region bake grows its supports", extra={"event": "region_growth", "bake_id": bake_id,
                                                          "detail": message, "jobs": len(growth.jobs)})
        self.kick()  # its jobs may all have been adopted: done already

    def _drop_growth(self, assembling: Sequence[str]) -> None:
        """Growth bakes of region bakes that are no longer assembling (cancelled, superseded,
        failed) are cancelled."""
        for bake_id, gid in list(self._growth.items()):
            if bake_id in assembling:
                continue
            self._growth.pop(bake_id, None)
            try:
                if self.farm.bake_row(gid)["state"] in ACTIVE_BAKE_STATES:
                    self.farm.cancel_bake(gid)
            except Exception:  # pragma: no cover - finished meanwhile, or database away
                log.warning("cannot cancel a growth bake", extra={"event": "assembly_error", "bake_id": gid})

    def _assemble(self, bake_id: str) -> None:
        from ..store import storage_failure

        farm = self.farm
        jobs: list[dict] = []
        try:
            bake = farm.bake_row(bake_id)
            jobs = farm.jobs(bake_id)
            if bake.get("region"):
                from .region_assemble import Growth, assemble_region_bake

                result = assemble_region_bake(bake, jobs, self.store, self.zones_root, self.results_root,
                                              farm.done_results)
                if isinstance(result, Growth):
                    self._grow(bake, result)
                    return
            else:
                picked = time.time()
                stream = self.streamer.claim(bake_id) if self.streamer is not None else None
                claimed = time.time()  # a streaming step in progress finishes first
                result = assemble_bake(bake, jobs, self.store, self.zones_root, self.results_root, stream)
                result["timings"].update(picked=picked, claimed=claimed)
                if stream is not None and stream.prepared_at:
                    result["timings"]["stream_prepared"] = stream.prepared_at
            farm.finish_assembly(bake_id, result)
            with self._mu:
                self._retry.pop(bake_id, None)
            log.info("bake assembled", extra={"event": "bake_assembled", "bake_id": bake_id, "path": result["dir"]})
            return
        except TileInvalid as e:
            with self._mu:
                self._retry.pop(bake_id, None)
            try:
                if e.corrupt_blob:  # a re-upload of the same bytes must not meet the corrupt copy
                    self.store.delete(e.corrupt_blob)
                state = farm.reopen_job(bake_id, e.job_name, str(e))
                log.warning("assembly refused a stored result: the job is baked again",
                            extra={"event": "assembly_requeued", "bake_id": bake_id, "job_id": e.job_name,
                                   "detail": str(e), "state": state})
            except Exception:  # pragma: no cover - database away: the next round retries
                log.exception("cannot requeue", extra={"event": "assembly_error", "bake_id": bake_id})
            return
        except Exception as e:
            error = e
        # room to copy the tiles and write slices and textures of about their size, with a margin
        need = sum(int(j.get("result_size") or 0) for j in jobs) * 4 + (16 << 20)
        # a write that fails for want of space names no file: the results folder is where it was
        named = getattr(error, "filename", None) is not None
        failure = (storage_failure(error) if named else
                   storage_failure(error, self.results_root, what="results folder"))
        why = str(failure) if failure is not None else disk_trouble(self.results_root, self.store, need)
        if why is None:
            log.error("assembly failed", exc_info=error, extra={"event": "assembly_failed", "bake_id": bake_id})
            with self._mu:
                self._retry.pop(bake_id, None)
            try:
                farm.finish_assembly(bake_id, None, error=f"{type(error).__name__}: {error}")
            except Exception:  # pragma: no cover
                pass
            return
        with self._mu:
            _, wait = self._retry.get(bake_id, (0.0, 0.0))
            wait = min(self.retry_max_s, wait * 2 if wait else self.retry_s)
            self._retry[bake_id] = (time.monotonic() + wait, wait)
        message = f"assembly waiting: {why}; retrying in {wait:g} s (the done jobs are kept)"
        log.warning("assembly deferred", extra={"event": "assembly_deferred", "bake_id": bake_id, "detail": message})
        try:
            farm.defer_assembly(bake_id, message)
        except Exception:  # pragma: no cover - database away too
            pass
