"""Streaming assembly: a bake's levels are stitched and filled as their last tiles land.

The :class:`~bakefarm.farm.assemble.Assembler` passes every ``done`` event of the queue to
:meth:`Streamer.job_done`; one background thread fetches that job's tile (checked as
:func:`~bakefarm.farm.assemble.fetch_tile` checks every tile) into the bake's assembly folder,
and when a level has all its tiles it stitches and fills the level
(:func:`bakefarm.slices.stitch_level`, :func:`~bakefarm.slices.fill_level`) and writes its
slice and slice preview, as :func:`bakefarm.bake.write_outputs` would.  When the bake's last
job is done, :func:`~bakefarm.farm.assemble.assemble_bake` :meth:`claims <Streamer.claim>` what
is ready: the levels whose tiles are still the jobs' recorded results are not done again, so
what is left after the last tile is that tile's level, the textures, the previews and the
manifest.

It is a memo, never a source of truth: a level is used only when every one of its jobs' result
hashes equals the one it was stitched from, anything that fails here (a tile refused, a store
away) is dropped with a log line and done again by the assembly itself, which reports it.  Region
bakes and bakes the farm does not assemble are not streamed.  The fill of a whole level is the
same whenever it runs, so streaming cannot change a byte (tests/farm/test_stream_assembly.py).
"""

from __future__ import annotations

import json
import logging
import queue
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..store import BlobStore

if TYPE_CHECKING:
    from ..bake import PreparedLevel
    from ..queue.machine import Farm

__all__ = ["BakeStream", "Streamer"]

log = logging.getLogger("bakefarm.farm")


@dataclass
class BakeStream:
    """What the streamer holds of one bake: its plan, the tiles fetched (job -> result sha256),
    and the levels prepared, each with the result hashes of its jobs."""

    bake_id: str
    product: str
    zone: Any
    lighting: Any
    jobs: list[dict]
    work: Path  # the bake's assembly folder (bakefarm.farm.assemble.assembly_dir)
    tiles: dict[str, str] = field(default_factory=dict)
    levels: dict[int, tuple[dict[str, str], PreparedLevel]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)
    claimed: bool = False
    #: files already in the store: path -> (sha256, size, mtime_ns) when it was put (publish skips them)
    stored: dict[Path, tuple[str, int, int]] = field(default_factory=dict)
    prepared_at: float = 0.0  # when the last level was prepared (UNIX s; the tail's split)

    @property
    def tiles_dir(self) -> Path:
        return self.work / "tiles"

    @property
    def staged(self) -> Path:
        return self.work / "out"

    def level_jobs(self, level: int) -> list[dict]:
        return [j for j in self.jobs if int(j["level"]) == level]

    def prepared(self, results: dict[str, str | None]) -> dict[tuple[str, int], PreparedLevel]:
        """The prepared levels whose tiles are the jobs' results ``results`` (job -> sha256) now;
        the files of the others are removed."""
        out = {}
        for k, (key, lv) in sorted(self.levels.items()):
            if all(results.get(j) == sha for j, sha in key.items()):
                out[(self.product, k)] = lv
            else:
                for p in (lv.slice_path, lv.preview_path, lv.error_path):
                    if p is not None:
                        p.unlink(missing_ok=True)
        return out


class Streamer:
    """The background thread that prepares levels of the bakes being baked (module docstring)."""

    def __init__(self, farm: Farm, store: BlobStore, zones_root: Path, results_root: Path):
        self.farm = farm
        self.store = store
        self.zones_root = Path(zones_root)
        self.results_root = Path(results_root)
        self._queue: queue.Queue[tuple[str, str | None, str | None] | None] = queue.Queue()
        self._bakes: dict[str, BakeStream | None] = {}  # None: not streamed (region, unassembled, failed)
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._loop, name="bakefarm-stream", daemon=True)
        self.prepared_levels = 0  # levels stitched and filled ahead of their bake's assembly (a count to report)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=30)

    # ------------------------------------------------------------------ events (any thread)
    def job_done(self, bake_id: str, job_id: str, sha256: str) -> None:
        if self._bakes.get(bake_id, True) is None:  # known not to stream: no thread wake-up per tile
            return
        self._queue.put((bake_id, job_id, sha256))

    def forget(self, bake_id: str) -> None:
        """The bake ended (cancelled, failed): what was prepared goes (in the thread's order)."""
        self._queue.put((bake_id, None, None))

    # ------------------------------------------------------------------ the final assembly
    def claim(self, bake_id: str) -> BakeStream | None:
        """What was prepared of ``bake_id`` (None: nothing), for its final assembly; from now on
        the streamer leaves the bake alone (a step in progress finishes first)."""
        with self._lock:
            st = self._bakes.get(bake_id)
            self._bakes[bake_id] = None
        if st is None:
            return None
        with st.lock:
            st.claimed = True
        return st

    # ------------------------------------------------------------------ the thread
    def drain(self) -> None:
        """Wait until every event given so far is handled (tests: tiles landing one by one)."""
        self._queue.join()

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                bake_id, job_id, sha = item
                try:
                    if job_id is None:
                        self._drop(bake_id)
                    else:
                        self._step(bake_id, job_id, sha)
                except Exception as e:  # a memo: the assembly does it again and reports
                    log.warning(f"streaming assembly of bake {bake_id} stopped: {type(e).__name__}: {e}",
                                extra={"event": "stream_dropped", "bake_id": bake_id, "job_id": job_id})
                    self._drop(bake_id)
            finally:
                self._queue.task_done()

    def _drop(self, bake_id: str) -> None:
        with self._lock:
            st = self._bakes.get(bake_id)
            self._bakes[bake_id] = None
        if st is not None:
            with st.lock:
                if not st.claimed:
                    shutil.rmtree(st.work, ignore_errors=True)

    def _bake(self, bake_id: str) -> BakeStream | None:
        with self._lock:
            if bake_id in self._bakes:
                return self._bakes[bake_id]
        from ..states import ACTIVE_BAKE_STATES
        from .assemble import assembly_dir
        from .submit import materialise, plan_bake
        from .tiling import planned_tile_size

        bake = self.farm.bake_row(bake_id)
        plan = None
        # a bake already assembling is assembled whole; region bakes have their own assembly
        if bake["state"] in ACTIVE_BAKE_STATES and not bake.get("region") and bake.get("assemble", True):
            zone_dir = materialise(self.store, self.zones_root, bake["zone"], json.loads(bake["inputs"]))
            # cut at the tile size the farm chose when it was submitted (bakefarm.farm.tiling)
            plan = plan_bake(zone_dir, bake["tod"], bake["product"], bake["quality"], bake["samples"],
                             max_jobs=None, tile_size=planned_tile_size(self.farm.jobs(bake_id)))
        with self._lock:
            if bake_id in self._bakes:  # claimed meanwhile
                return self._bakes[bake_id]
            st = None
            if plan is not None:
                work = assembly_dir(self.results_root, bake_id)
                shutil.rmtree(work, ignore_errors=True)
                (work / "tiles").mkdir(parents=True)
                st = BakeStream(bake_id, bake["product"], *plan, work)
            self._bakes[bake_id] = st
            return st

    def _step(self, bake_id: str, job_id: str, sha: str) -> None:
        st = self._bake(bake_id)
        if st is None:
            return
        with st.lock:
            if st.claimed:
                return
            job = next((j for j in st.jobs if j["job_id"] == job_id), None)
            if job is None:
                raise RuntimeError(f"job {job_id} is not in the bake's plan")
            from .assemble import fetch_tile

            t = job["tile"]
            fetch_tile(self.store, job_id, sha, st.product, int(t["width"]), int(t["height"]),
                       st.tiles_dir / f"{job_id}.exr")
            st.tiles[job_id] = sha
            level = int(job["level"])
            members = st.level_jobs(level)
            if all(j["job_id"] in st.tiles for j in members):
                st.levels.pop(level, None)
                key = {j["job_id"]: st.tiles[j["job_id"]] for j in members}
                st.levels[level] = (key, self._prepare(st, level, members))
                st.prepared_at = time.time()
                self.prepared_levels += 1

    def _prepare(self, st: BakeStream, level: int, members: list[dict]) -> PreparedLevel:
        """Stitch and fill one level, and write its slice and slice preview as write_outputs does."""
        from ..bake import PreparedLevel
        from ..slices import fill_level, slice_attributes, stitch_level, write_preview_png, write_slice_exr

        zone, product = st.zone, st.product
        img = stitch_level(product, level, zone.level_size(level),
                           [(j, st.tiles_dir / f"{j['job_id']}.exr") for j in members])
        filled, res = fill_level(img, zone.bake.min_valid_fraction)
        if res.empty and product != "height":  # filled from another level at the end (write_outputs)
            return PreparedLevel(filled, res)
        attrs = slice_attributes(zone, filled, samples=st.jobs[0]["samples"], seed=zone.bake.seed,
                                 baker_version=filled.attrs.get("baker_version", "unknown"),
                                 tod=st.lighting.name if st.lighting and product == "irradiance" else None,
                                 min_valid_fraction=zone.bake.min_valid_fraction)
        sl = write_slice_exr(st.staged / "slices" / f"{product}_L{level}.exr", filled, attrs)
        pv = write_preview_png(st.staged / "previews" / f"{product}_L{level}.png", filled)
        err = None
        if product != "height":
            from ..error_preview import write_error_preview_png

            err = write_error_preview_png(st.staged / "previews" / f"{product}_error_L{level}.png", filled)
        for p in (sl, pv, err):  # into the store now: the assembly's publish then only checks them
            if p is not None:
                stat = p.stat()
                st.stored[p] = (self.store.put_file(p), stat.st_size, stat.st_mtime_ns)
        return PreparedLevel(filled, res, sl, pv, err)
