"""The queue of waiting leases: long polls that found no job wait here in arrival order, and one
dispatcher hands them jobs as jobs come.

Before, every waiting long poll asked the database itself when woken (each notification, and
every 2 s): at 1,000 workers most of the database's transactions were idle polls finding
nothing, and a bake's jobs went out only as fast as the woken polls got through the pool
(docs/results.md, "Fleet").  Now a waiter asks nothing: on each notification (and every
``RECHECK_S``, for jobs another scheduler queued) the dispatcher leases for the waiters in
order, one lease at first and up to ``parallel`` at a time (the database threads) while they
find jobs, and stops at the first that finds
nothing -- unless jobs are queued that some worker is excluded from, asked once a round, then
at the second.  A waiter that got nothing goes to the back.  Each lease is still
``Farm.lease`` for that worker: the same exactly-once claim, exclusions, blocklists and fair
share as a lease asked directly.
"""

from __future__ import annotations

import asyncio
import itertools
from collections import deque

from .logs import log

__all__ = ["LeaseQueue", "lease_queue", "RECHECK_S"]

#: how often the dispatcher looks without a notification (jobs of another scheduler process)
RECHECK_S = 2.0


class LeaseQueue:
    def __init__(self, st, parallel: int):
        self.st = st
        self.parallel = max(1, parallel)
        self.waiting: dict[int, tuple[str, asyncio.Future]] = {}  # arrival order
        self._keys = itertools.count()
        self._wake = asyncio.Event()
        st.notifier.listeners.append(self._wake.set)
        self._task = asyncio.get_running_loop().create_task(self._run())
        st.tasks.append(self._task)

    def join(self, worker_id: str, kick: bool) -> asyncio.Future:
        """Wait for a job; ``kick``: a notification came since the caller last asked."""
        fut = asyncio.get_running_loop().create_future()
        self.waiting[next(self._keys)] = (worker_id, fut)
        if kick:
            self._wake.set()
        return fut

    def leave(self, fut: asyncio.Future) -> bool:
        """Stop waiting; False if a job (or an error) was handed over meanwhile: take it."""
        if fut.done():
            return False
        fut.cancel()
        for key, (_, f) in list(self.waiting.items()):
            if f is fut:
                del self.waiting[key]
        return True

    async def _run(self) -> None:
        while True:
            try:
                await asyncio.wait_for(self._wake.wait(), RECHECK_S)
            except TimeoutError:
                pass
            self._wake.clear()
            if self.waiting:
                try:
                    await self._round()
                except Exception:  # pragma: no cover - keep dispatching
                    log.exception("lease dispatch failed", extra={"event": "dispatch_error"})

    async def _round(self) -> None:
        st = self.st
        pending = deque(self.waiting.items())
        running: set[asyncio.Task] = set()
        checked = stop = False
        width = 1  # leases under way: one first, doubling with each job found (a round that finds
        # nothing asks once, not `parallel` times)
        while True:
            while not stop and pending and len(running) < width:
                key, (worker_id, fut) = pending.popleft()
                if not fut.done():
                    running.add(asyncio.ensure_future(self._lease(key, worker_id, fut)))
            if not running:
                return
            done, running = await asyncio.wait(running, return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                key, worker_id, fut, grant, error = task.result()
                if error is not None:
                    stop = True
                    self.waiting.pop(key, None)
                    if not fut.done():
                        fut.set_exception(error)
                elif grant is None:
                    entry = self.waiting.pop(key, None)
                    if entry is not None:
                        self.waiting[key] = entry  # to the back
                    if checked or stop:
                        stop = True
                    else:  # nothing for this worker: nothing at all, or only jobs it may not take?
                        checked = True
                        try:
                            stop = not await st.run(st.farm.has_leasable)
                        except Exception:  # the database: the leases under way still end here
                            log.exception("lease dispatch failed", extra={"event": "dispatch_error"})
                            stop = True
                elif fut.done():  # the waiter left meanwhile (its wait ended, its client went away)
                    await self._release(worker_id, grant)
                else:
                    self.waiting.pop(key, None)
                    fut.set_result(grant)
                    width = min(self.parallel, width * 2)

    async def _release(self, worker_id: str, grant) -> None:
        try:
            await self.st.run(self.st.farm.release, worker_id, grant.lease_id, "the long poll ended first")
        except Exception:  # it expires instead
            log.exception("lease release failed", extra={"event": "dispatch_error", "lease_id": grant.lease_id})

    async def _lease(self, key: int, worker_id: str, fut: asyncio.Future):
        st, n = self.st, self.st.notifier
        generation, asked_at = n.generation, n.loop.time()
        try:
            grant = await st.run(st.farm.lease, worker_id)
        except Exception as e:  # the waiter answers it as a direct lease would
            return key, worker_id, fut, None, e
        if grant is None:
            n.found_empty(generation, asked_at)
        return key, worker_id, fut, grant, None


def lease_queue(st) -> LeaseQueue:
    """The scheduler's lease queue (made, with its dispatcher task, on the first wait)."""
    if st.lease_queue is None:
        st.lease_queue = LeaseQueue(st, st.notifier.parallel)
    return st.lease_queue
