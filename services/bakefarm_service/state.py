"""What a running scheduler holds: settings, the queue, the store, metrics, the assembler."""

from __future__ import annotations

import asyncio
import functools
import threading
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
    """One thread that assembles finished bakes (and, after a restart, the ones left half done)."""

    def __init__(self, state: "FarmState"):
        self.state = state
        self._kick = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bakefarm-assembler", daemon=True)

    def start(self) -> None:
        self._thread.start()
        self.kick()

    def kick(self) -> None:
        self._kick.set()

    def stop(self) -> None:
        self._stop.set()
        self._kick.set()
        self._thread.join(timeout=30)

    def _loop(self) -> None:
        from .zonework import assemble_bake

        st = self.state
        while not self._stop.is_set():
            self._kick.wait(timeout=5.0)
            self._kick.clear()
            try:
                ids = st.farm.bakes_to_assemble()
            except Exception:  # pragma: no cover - database away: try later
                log.exception("cannot list bakes to assemble", extra={"event": "assembly_error"})
                continue
            for bake_id in ids:
                if self._stop.is_set():
                    return
                try:
                    bake = st.farm.bake_row(bake_id)
                    jobs = st.farm.jobs(bake_id)
                    result = assemble_bake(bake, jobs, st.store, st.settings.zones_path, st.settings.results_path)
                    st.farm.finish_assembly(bake_id, result)
                    log.info("bake assembled", extra={"event": "bake_assembled", "bake_id": bake_id,
                                                      "path": result["dir"]})
                except Exception as e:
                    log.exception("assembly failed", extra={"event": "assembly_failed", "bake_id": bake_id})
                    try:
                        st.farm.finish_assembly(bake_id, None, error=f"{type(e).__name__}: {e}")
                    except Exception:  # pragma: no cover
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
