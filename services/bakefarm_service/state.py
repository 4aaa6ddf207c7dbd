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
