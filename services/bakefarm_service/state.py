"""What a running scheduler holds: settings, the queue, the store, metrics, the assembler
(:class:`bakefarm.farm.assemble.Assembler`)."""

from __future__ import annotations

import asyncio
import functools
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from bakefarm.farm.assemble import Assembler
from bakefarm.queue.machine import Farm
from bakefarm.store import BlobStore

from .metrics import FarmMetrics
from .settings import Settings

__all__ = ["FarmState", "Notifier", "iso"]


def iso(ts: float | None) -> str | None:
    if ts is None:
        return None
    return datetime.fromtimestamp(ts, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


#: how long "a lease found no job" stands without a new notification (seconds)
EMPTY_RECHECK_S = 0.5


class Notifier:
    """Wakes long-polling lease requests when jobs become leasable (thread-safe ``notify``), and
    keeps the woken from all asking the database at once: a lease that found no job marks the
    queue empty until the next notification (or EMPTY_RECHECK_S), and waiting leases ask at most
    ``probes`` at a time and not at all while the mark stands. Without it every notification
    and every 2 s re-poll of each waiting worker was a query: at 1,000 workers most of the
    database's transactions (docs/results.md, "Fleet")."""

    def __init__(self, loop: asyncio.AbstractEventLoop, probes: int = 1):
        self.loop = loop
        self._event = asyncio.Event()
        self.generation = 0  # notifications so far
        self._empty_generation = -1
        self._empty_at = 0.0
        self.probes = asyncio.Semaphore(probes)

    def current(self) -> asyncio.Event:
        return self._event

    def _fire(self) -> None:
        self.generation += 1
        ev, self._event = self._event, asyncio.Event()
        ev.set()

    def notify(self) -> None:
        try:
            self.loop.call_soon_threadsafe(self._fire)
        except RuntimeError:  # loop closed
            pass

    def known_empty(self) -> bool:
        """A lease asked since the last notification, less than EMPTY_RECHECK_S ago, found no job."""
        return self._empty_generation == self.generation and self.loop.time() - self._empty_at < EMPTY_RECHECK_S

    def found_empty(self, generation: int, asked_at: float) -> None:
        """A lease asked at ``asked_at`` (loop time), after notification ``generation``, found no job."""
        if generation == self.generation:  # else jobs may have come since it asked
            self._empty_generation, self._empty_at = generation, asked_at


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
