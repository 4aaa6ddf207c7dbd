"""What a running scheduler holds: settings, the queue, the store, metrics, the assembler."""

from __future__ import annotations

import asyncio
import functools
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any, Callable

from bakefarm.queue.machine import Farm
from bakefarm.store import BlobStore

from .logs import log
from .metrics import FarmMetrics
from .settings import Settings

__all__ = ["FarmState", "Notifier", "Assembler", "iso"]


def iso(ts: float | None) -> str | None:
    if ts is None:
        return None
    return datetime.fromtimestamp(ts, timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class Notifier:
    """Wakes long-polling lease requests when jobs become leasable (thread-safe ``notify``)."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self._event = asyncio.Event()

    def current(self) -> asyncio.Event:
        return self._event

    def _fire(self) -> None:
        ev, self._event = self._event, asyncio.Event()
        ev.set()

    def notify(self) -> None:
        try:
            self.loop.call_soon_threadsafe(self._fire)
        except RuntimeError:  # loop closed
            pass


class Assembler:
    """One thread that assembles finished bakes (and, after a restart, the ones left half done).

    A full or read-only disk (results folder or store) does not fail the bake: it stays
    ``assembling`` with a message saying why and when the next try is, and is retried with a
    doubling wait (``assembly_retry_s`` .. ``assembly_retry_max_s``).  A stored tile that
    cannot be assembled sends its job back to the queue.  At start, the work folders of
    assemblies killed by an earlier run are removed."""

    def __init__(self, state: "FarmState"):
        self.state = state
        self._kick = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bakefarm-assembler", daemon=True)
        self._retry: dict[str, tuple[float, float]] = {}  # bake id -> (monotonic time of next try, wait)

    def start(self) -> None:
        from .zonework import clean_stale_assemblies

        for p in clean_stale_assemblies(self.state.settings.results_path):
            log.warning("removed the work folder of an interrupted assembly",
                        extra={"event": "assembly_cleaned", "path": str(p)})
        self._thread.start()
        self.kick()

    def kick(self) -> None:
        self._kick.set()

    def stop(self) -> None:
        self._stop.set()
        self._kick.set()
        self._thread.join(timeout=30)

    def _timeout(self) -> float:
        if not self._retry:
            return 5.0
        return max(0.05, min(5.0, min(t for t, _ in self._retry.values()) - time.monotonic()))

    def _loop(self) -> None:
        st = self.state
        while not self._stop.is_set():
            self._kick.wait(timeout=self._timeout())
            self._kick.clear()
            try:
                ids = st.farm.bakes_to_assemble()
            except Exception:  # pragma: no cover - database away: try later
                log.exception("cannot list bakes to assemble", extra={"event": "assembly_error"})
                continue
            self._retry = {k: v for k, v in self._retry.items() if k in ids}
            for bake_id in ids:
                if self._stop.is_set():
                    return
                due = self._retry.get(bake_id)
                if due is not None and due[0] > time.monotonic():
                    continue
                self._assemble(bake_id)

    def _assemble(self, bake_id: str) -> None:
        from bakefarm.store import storage_failure

        from .zonework import TileInvalid, assemble_bake, disk_trouble

        st = self.state
        jobs: list[dict] = []
        try:
            bake = st.farm.bake_row(bake_id)
            jobs = st.farm.jobs(bake_id)
            result = assemble_bake(bake, jobs, st.store, st.settings.zones_path, st.settings.results_path)
            st.farm.finish_assembly(bake_id, result)
            self._retry.pop(bake_id, None)
            log.info("bake assembled", extra={"event": "bake_assembled", "bake_id": bake_id, "path": result["dir"]})
            return
        except TileInvalid as e:
            self._retry.pop(bake_id, None)
            try:
                if e.corrupt_blob:  # a re-upload of the same bytes must not meet the corrupt copy
                    st.store.delete(e.corrupt_blob)
                state = st.farm.reopen_job(bake_id, e.job_name, str(e))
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
        failure = storage_failure(error)
        why = str(failure) if failure is not None else disk_trouble(st.settings.results_path, st.store, need)
        if why is None:
            log.error("assembly failed", exc_info=error, extra={"event": "assembly_failed", "bake_id": bake_id})
            self._retry.pop(bake_id, None)
            try:
                st.farm.finish_assembly(bake_id, None, error=f"{type(error).__name__}: {error}")
            except Exception:  # pragma: no cover
                pass
            return
        _, wait = self._retry.get(bake_id, (0.0, 0.0))
        wait = min(st.settings.assembly_retry_max_s, wait * 2 if wait else st.settings.assembly_retry_s)
        self._retry[bake_id] = (time.monotonic() + wait, wait)
        message = f"assembly waiting: {why}; retrying in {wait:g} s (the done jobs are kept)"
        log.warning("assembly deferred", extra={"event": "assembly_deferred", "bake_id": bake_id, "detail": message})
        try:
            st.farm.defer_assembly(bake_id, message)
        except Exception:  # pragma: no cover - database away too
            pass


@dataclass
class FarmState:
    settings: Settings
    farm: Farm
    store: BlobStore
    metrics: FarmMetrics
    executor: ThreadPoolExecutor
    notifier: Notifier
    revision: str
    assembler: Assembler | None = None
    tasks: list[asyncio.Task] = field(default_factory=list)

    inline: bool = False

    async def run(self, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        """Run a (blocking) state machine call.  SQLite (``inline``): right here on the event
        loop -- its calls take a fraction of a millisecond, it takes one writer at a time
        anyway, and a hop to a thread would cost about as much as the call.  PostgreSQL: on
        the database thread pool, so that calls overlap."""
        if self.inline:
            return fn(*args, **kw)
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self.executor, functools.partial(fn, *args, **kw))
