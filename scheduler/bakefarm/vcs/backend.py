"""Where the watcher's bakes run: the farm's queue (in the scheduler) or a local baker.

Both backends take a :class:`BakeRequest` (one product, its materialised zone folder, its
inputs hash) and end with a result folder in the layout of :func:`bakefarm.bake.write_outputs`
(``<product>.exr``, ``previews/<product>_contact.png``, ``slices/``, ``manifest.json``), from
which :func:`package_result` takes the files that are checked in.

* :class:`FarmBackend` -- bakes are farm bakes (``source = "commit"``, ``source_ref = commit``),
  inputs go to the blob store, and :func:`bakefarm.farm.submit.submit` queues them exactly as the
  API does: the key is the one inputs key, equal to the watcher's inputs hash (checked), so a
  bake submitted by hand with the same inputs is found and not baked again, and the other way
  round.  Workers bake, the scheduler's assembler assembles.  A bake whose key already has a
  bake that is not failed or cancelled is not baked again;
  superseding a bake cancels its queued jobs (:meth:`bakefarm.queue.machine.Farm.supersede_bake`)
  while leased jobs finish and their results stay in the store.
* :class:`LocalBackend` -- ``bakefarm bake`` in a thread, results cached by inputs hash in a
  folder.  For a farm-less setup and for tests of the library pieces.
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from ..states import FINAL_BAKE_STATES, AttemptOutcome, BackendState, BakeState
from .changes import ProductKey, texture_name

__all__ = ["BakeRequest", "BakeStatus", "Backend", "LocalBackend", "FarmBackend", "package_result",
           "ResultError"]

log = logging.getLogger("bakefarm.vcs")


class ResultError(Exception):
    """A finished bake's folder lacks what a check-in needs."""


@dataclass
class BakeRequest:
    key: ProductKey
    inputs_hash: str
    source_commit: str
    zone_dir: Path
    quality: str
    samples: int | None = None
    baker: str | None = None  # the baker version in the inputs hash (default: the package version)


@dataclass
class BakeStatus:
    state: BackendState
    message: str = ""
    timings: dict = field(default_factory=dict)  # created/started/jobs_done/finished (UNIX s), when known


class Backend(Protocol):
    def cached(self, req: BakeRequest) -> str | None: ...
    def submit(self, req: BakeRequest) -> str: ...
    def status(self, handle: str) -> BakeStatus: ...
    def supersede(self, handle: str, by: str) -> None: ...
    def fetch_result(self, handle: str, dest: Path) -> Path: ...
    # optional: ``result_files(handle, key) -> {name: bytes}``, package_result of the result without a folder
    def report_failure(self, req: BakeRequest | None, key: ProductKey, commit: str, message: str) -> str | None: ...


def package_result(key: ProductKey, result_dir: Path) -> dict[str, bytes]:
    """The files of a product folder in the repository: the texture and its previews
    (``<product>.exr``, ``<product>_contact.png``, ``<product>_section.png``)."""
    tex = result_dir / texture_name(key.product)
    if not tex.is_file():
        raise ResultError(f"{key}: the bake's result has no {tex.name}")
    files = {tex.name: tex.read_bytes()}
    prev = result_dir / "previews"
    for name in (f"{key.product}_contact.png", f"{key.product}_section.png"):
        p = prev / name
        if p.is_file():
            files[name] = p.read_bytes()
    return files


# --------------------------------------------------------------------------- local


class LocalBackend:
    """``bakefarm bake`` of one product at a time in a background thread (all cores each)."""

    def __init__(self, cache_dir: Path | str, *, worker: str | Path | None = None, threads: int | None = None,
                 parallel: int = 1):
        self.cache_dir = Path(cache_dir).absolute()
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        self.worker = worker
        self.threads = threads
        self._pool = ThreadPoolExecutor(parallel, thread_name_prefix="bakefarm-vcs-bake")
        self._futures: dict[str, Future] = {}
        self._messages: dict[str, str] = {}
        self._superseded: set[str] = set()
        self._times: dict[str, dict] = {}
        self._lock = threading.Lock()
        self.submitted: list[str] = []  # product keys, in order (tests and benchmarks look)
        self.failures: list[dict] = []

    def _dir(self, h: str) -> Path:
        return self.cache_dir / h

    def cached(self, req: BakeRequest) -> str | None:
        return req.inputs_hash if (self._dir(req.inputs_hash) / ".complete").is_file() else None

    def submit(self, req: BakeRequest) -> str:
        h = req.inputs_hash
        with self._lock:
            f = self._futures.get(h)
            if f is not None and not f.done():
                return h
            if (self._dir(h) / ".complete").is_file():
                return h
            self.submitted.append(str(req.key))
            self._superseded.discard(h)
            self._times[h] = {"created": time.time()}
            self._futures[h] = self._pool.submit(self._bake, req)
        return h

    def _bake(self, req: BakeRequest) -> None:
        from ..bake import bake

        h = req.inputs_hash
        self._times[h]["started"] = time.time()
        final = self._dir(h)
        tmp = Path(tempfile.mkdtemp(dir=self.cache_dir, prefix=f".{h[:12]}."))
        try:
            bake(req.zone_dir, req.key.tod, tmp, quality=req.quality, products=(req.key.product,),
                 samples=req.samples, threads=self.threads, worker=self.worker, progress=False)
            (tmp / ".complete").write_text(json.dumps({"key": str(req.key), "commit": req.source_commit}))
            shutil.rmtree(final, ignore_errors=True)
            tmp.rename(final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        finally:
            self._times[h]["finished"] = time.time()

    def status(self, handle: str) -> BakeStatus:
        with self._lock:
            f = self._futures.get(handle)
            times = dict(self._times.get(handle, {}))
        if f is None:
            if (self._dir(handle) / ".complete").is_file():
                return BakeStatus(BackendState.DONE, timings=times)
            return BakeStatus(BackendState.LOST, "not known to this process (restarted?)")
        if not f.done():
            return BakeStatus(BackendState.RUNNING, timings=times)
        if f.cancelled():
            return BakeStatus(BackendState.CANCELLED, "superseded before it started", times)
        e = f.exception()
        if e is not None:
            return BakeStatus(BackendState.FAILED, str(e) or type(e).__name__, times)
        if handle in self._superseded:
            return BakeStatus(BackendState.CANCELLED, "superseded (its result is kept as cache)", times)
        return BakeStatus(BackendState.DONE, timings=times)

    def supersede(self, handle: str, by: str) -> None:
        with self._lock:
            f = self._futures.get(handle)
            self._superseded.add(handle)
        if f is not None:
            f.cancel()  # only if it has not started; a running bake finishes into the cache

    def fetch_result(self, handle: str, dest: Path) -> Path:
        src = self._dir(handle)
        if not (src / ".complete").is_file():
            raise ResultError(f"no finished result for {handle[:12]}")
        return src

    def result_files(self, handle: str, key: ProductKey) -> dict[str, bytes]:
        """The files of ``key``'s folder in the repository from a finished bake (package_result)."""
        return package_result(key, self.fetch_result(handle, self._dir(handle)))

    def report_failure(self, req, key: ProductKey, commit: str, message: str) -> str | None:
        self.failures.append({"key": str(key), "commit": commit, "message": message})
        return None

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


# --------------------------------------------------------------------------- farm


class FarmBackend:
    """Bakes through the scheduler's queue, in the scheduler's process.

    ``farm`` is a :class:`bakefarm.queue.machine.Farm`, ``store`` the blob store, ``zones_root``
    where the service materialises submitted zones (its ``Settings.zones_path``).
    """

    TERMINAL = FINAL_BAKE_STATES

    def __init__(self, farm, store, zones_root: Path, *, on_queued=None):
        self.farm = farm
        self.store = store
        self.zones_root = Path(zones_root)
        self.on_queued = on_queued
        self.submitted: list[str] = []

    def _files(self, req: BakeRequest) -> list[dict]:
        from ..zones import load_lighting, load_zone, sha256_file

        zone = load_zone(req.zone_dir)
        files = list(zone.input_files())
        if req.key.product == "irradiance":
            files += load_lighting(zone, req.key.tod).input_files()
        out, seen = [], set()
        for f in files:
            rel = Path(f).resolve().relative_to(zone.root.resolve()).as_posix()
            if rel in seen:
                continue
            seen.add(rel)
            out.append({"path": rel, "sha256": sha256_file(f), "size": Path(f).stat().st_size, "abs": Path(f)})
        return out

    def cached(self, req: BakeRequest) -> str | None:
        b = self.farm.find_bake(req.inputs_hash)
        if b is not None and b["state"] == BakeState.DONE and b.get("result"):
            return b["id"]
        return None

    def submit(self, req: BakeRequest) -> str:
        b = self.farm.find_bake(req.inputs_hash)
        if b is not None and b["state"] not in (BakeState.FAILED, BakeState.CANCELLED):
            return b["id"]  # baking (or baked) already
        from ..farm.submit import BakeSpec, enqueue, prepare
        from ..farm.tiling import fleet_of

        files = self._files(req)
        for f in files:
            if not self.store.has(f["sha256"]):
                self.store.put_file(f["abs"], f["sha256"])
        spec = BakeSpec(zone=req.key.zone, product=req.key.product, tod=req.key.tod,
                        files=[{"path": f["path"], "sha256": f["sha256"]} for f in files], quality=req.quality,
                        samples=req.samples, source="commit", source_ref=req.source_commit, baker=req.baker)
        prepared = prepare(self.store, self.zones_root, spec, fleet=fleet_of(self.farm))  # tiles for the workers online
        if prepared.key != req.inputs_hash:  # one key for the farm and the watcher (bakefarm.farm.inputs)
            raise RuntimeError(f"{req.key}: the farm's inputs key {prepared.key[:12]} differs from the watcher's "
                               f"inputs hash {req.inputs_hash[:12]} (a bug: report it)")
        sub = enqueue(self.farm, self.store, prepared)
        if not sub.deduplicated:
            self.submitted.append(str(req.key))
        return sub.bake_id

    def status(self, handle: str) -> BakeStatus:
        from bakefarm.queue.machine import NotFound

        try:
            b = self.farm.bake_row(handle)
        except NotFound:
            return BakeStatus(BackendState.LOST, f"no bake {handle}")
        times = {"created": b["created_at"], "started": b["started_at"], "finished": b["finished_at"]}
        state = b["state"]
        if state == BakeState.DONE:
            if b.get("assemble", True) and not b.get("result"):
                return BakeStatus(BackendState.FAILED, "the bake has no assembled result", times)
            try:
                ends = [a["ended_at"] for a in self.farm.attempts(handle) if a["outcome"] == AttemptOutcome.DONE
                        and a["ended_at"]]
                if ends:
                    times["jobs_done"] = max(ends)
            except Exception:  # pragma: no cover - timings are informative only
                pass
            try:  # the assembly's steps (bakefarm.farm.assemble): the split of the tail after the last job
                steps = json.loads(b.get("result") or "{}").get("timings") or {}
                times.update({k: float(v) for k, v in steps.items() if isinstance(v, (int, float))})
            except (ValueError, AttributeError):  # pragma: no cover - informative only
                pass
            return BakeStatus(BackendState.DONE, timings=times)
        if state in (BakeState.FAILED, BakeState.CANCELLED):
            return BakeStatus(BackendState(state), b.get("message") or state, times)
        return BakeStatus(BackendState.RUNNING, timings=times)

    def supersede(self, handle: str, by: str) -> None:
        from bakefarm.queue.machine import FarmError

        try:
            self.farm.supersede_bake(handle, f"superseded by commit {by}")
        except FarmError as e:
            log.info(f"bake {handle[:12]} not superseded: {e}", extra={"event": "vcs_supersede", "bake_id": handle})

    def fetch_result(self, handle: str, dest: Path) -> Path:
        b = self.farm.bake_row(handle)
        result = json.loads(b["result"] or "{}")
        dest = Path(dest)
        dest.mkdir(parents=True, exist_ok=True)
        for o in result.get("outputs", []):
            rel = o["path"]
            if rel.startswith("slices/") or rel.startswith("tiles/"):
                continue  # the check-in needs the textures, previews and manifest only
            target = (dest / rel).resolve()
            if not str(target).startswith(str(dest.resolve())):
                raise ResultError(f"bake {handle}: output path {rel!r} leaves the result folder")
            self.store.get_file(o["sha256"], target)
        return dest

    def result_files(self, handle: str, key: ProductKey) -> dict[str, bytes]:
        """The files of ``key``'s folder in the repository (:func:`package_result`'s) straight from
        the bake's outputs: the bytes the assembly of this process just handed off
        (:mod:`bakefarm.farm.handoff`), else the store's, checked against their hashes."""
        import hashlib

        from ..farm.handoff import HANDOFF
        from ..store import BlobError

        result = json.loads(self.farm.bake_row(handle)["result"] or "{}")
        tex = texture_name(key.product)
        wanted = {tex: tex, **{f"previews/{n}": n for n in (f"{key.product}_contact.png",
                                                             f"{key.product}_section.png")}}
        files: dict[str, bytes] = {}
        for o in result.get("outputs", []):
            name = wanted.get(o["path"])
            if name is None:
                continue
            data = HANDOFF.get(o["sha256"])
            if data is None:
                try:
                    data = self.store.get_bytes(o["sha256"])
                except BlobError as e:
                    raise ResultError(f"bake {handle}: {o['path']}: {e}") from None
                if hashlib.sha256(data).hexdigest() != o["sha256"]:
                    raise ResultError(f"bake {handle}: {o['path']}: blob {o['sha256']} is corrupt in the store")
            files[name] = data
        if tex not in files:
            raise ResultError(f"{key}: the bake's result has no {tex}")
        return {n: files[n] for n in (tex, *sorted(set(files) - {tex}))}  # package_result's order

    def report_failure(self, req, key: ProductKey, commit: str, message: str) -> str | None:
        fn = getattr(self.farm, "record_failed_bake", None)
        if fn is None:
            return None
        return fn(zone=key.zone, tod=key.tod, product=key.product, quality=req.quality if req else "final",
                  source="commit", source_ref=commit, message=message)
