"""The farm's last hour: ``GET /api/v1/farm/history`` (the dashboard's Farm charts).

One sampler task wakes every ``interval_s`` (10 s) and records one sample: the queue's depth
(jobs queued, jobs leased: one indexed count, on a thread of its own: about 7 ms for 12,000
queued jobs), the workers online, and how many jobs finished
and how many attempts failed since the last sample.  The finished and failed counts come from
the event hub's per-kind counters (an integer increment on the event loop per transition, no
query, no write), so the sampler costs dispatch one small query every 10 s whatever the rate.
Samples live in memory for an hour (360 of them).  When the scheduler starts, the jobs finished
in the hour before are read back once from the attempts, so a page opened just after a restart
still shows the past hour's throughput; the queue depth before the start is not known (null).
"""

from __future__ import annotations

import asyncio
import math
import os
import time
from collections import deque
from dataclasses import dataclass
from typing import Annotated

from fastapi import APIRouter, Query, Request
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import func, select

from bakefarm.queue.sql import A, J, W
from bakefarm.states import AttemptOutcome, JobState

from .events import EventHub, ViewAuth
from .logs import log
from .routers.common import API, errors

__all__ = ["FarmHistory", "router", "start_history"]

#: seconds between samples; BAKEFARM_HISTORY_INTERVAL_S changes it (the tests: a sample a second; 0: none)
INTERVAL_S = float(os.environ.get("BAKEFARM_HISTORY_INTERVAL_S") or 10.0)
KEEP_S = 3600.0
_FAILED_KINDS = ("requeued", "failed")  # an attempt that failed (retried), a job that failed for good


@dataclass(slots=True)
class _Sample:
    t: float
    queued: int | None  # None: before this scheduler started
    leased: int | None
    workers: int | None
    done: int
    failed: int | None


class FarmHistory:
    """The samples of the last ``keep_s`` seconds, one every ``interval_s``."""

    def __init__(self, farm, hub: EventHub, *, interval_s: float = INTERVAL_S, keep_s: float = KEEP_S):
        self.farm = farm
        self.hub = hub
        self.interval_s = interval_s
        self.keep_s = keep_s
        self.samples: deque[_Sample] = deque(maxlen=max(1, math.ceil(keep_s / interval_s)))
        self.started_at = time.time()
        self._counts = {"done": 0, "failed": 0}

    # ------------------------------------------------------------------ reads (a db thread)
    def backfill(self, now: float) -> None:
        """The hour before the start: jobs finished per interval, from the attempts (once)."""
        since = now - self.keep_s
        with self.farm.engine.connect() as conn:
            ends = conn.execute(select(A.c.ended_at).where(A.c.outcome == AttemptOutcome.DONE,
                                                           A.c.ended_at > since, A.c.ended_at <= now)).scalars()
            bins = [0] * self.samples.maxlen
            for t in ends:
                k = int((now - t) // self.interval_s)
                if 0 <= k < len(bins):
                    bins[len(bins) - 1 - k] += 1
        self.samples.clear()
        for i, n in enumerate(bins):
            t = now - (len(bins) - 1 - i) * self.interval_s
            self.samples.append(_Sample(t, None, None, None, n, None))

    def depth(self, now: float) -> tuple[int, int, int]:
        """Jobs queued, jobs leased (the state index), workers seen within a lease."""
        with self.farm.engine.connect() as conn:
            by_state = dict(conn.execute(select(J.c.state, func.count()).where(
                J.c.state.in_((JobState.QUEUED, JobState.LEASED))).group_by(J.c.state)).all())
            workers = conn.execute(select(func.count()).select_from(W).where(
                W.c.signed_off.is_(False), W.c.last_seen >= now - self.farm.config.lease_seconds)).scalar()
        return int(by_state.get(JobState.QUEUED, 0)), int(by_state.get(JobState.LEASED, 0)), int(workers or 0)

    # ------------------------------------------------------------------ the sampler (event loop)
    def _finished(self) -> tuple[int, int]:
        c = self.hub.counts
        done, failed = c.get("done", 0), sum(c.get(k, 0) for k in _FAILED_KINDS)
        d, f = done - self._counts["done"], failed - self._counts["failed"]
        self._counts = {"done": done, "failed": failed}
        return d, f

    def sample(self, now: float, queued: int, leased: int, workers: int) -> None:
        done, failed = self._finished()
        self.samples.append(_Sample(now, queued, leased, workers, done, failed))

    async def run(self, st) -> None:
        # the queries run on a thread of their own, never on the event loop (where SQLite's
        # farm calls run) nor on the database pool: dispatch does not wait for a sample
        loop = asyncio.get_running_loop()
        now = time.time()
        try:
            await loop.run_in_executor(None, self.backfill, now)
        except Exception:  # pragma: no cover - a history without the hour before
            log.exception("history backfill failed", extra={"event": "history_error"})
        self._finished()  # counts from here on
        while True:
            await asyncio.sleep(self.interval_s)
            now = time.time()
            try:
                q, leased, workers = await loop.run_in_executor(None, self.depth, now)
            except Exception:  # pragma: no cover - a gap, not a dead sampler
                log.exception("history sample failed", extra={"event": "history_error"})
                continue
            self.sample(now, q, leased, workers)


def start_history(app, st) -> FarmHistory | None:
    """The app's history, its sampler a task of ``st`` (cancelled when the app stops)."""
    interval = float(os.environ.get("BAKEFARM_HISTORY_INTERVAL_S") or INTERVAL_S)
    if interval <= 0:  # 0: no history (the benchmark's baseline); the endpoint answers no samples
        app.state.history = None
        return None
    h = app.state.history = FarmHistory(st.farm, app.state.events, interval_s=interval)
    st.tasks.append(asyncio.create_task(h.run(st)))
    return h


# ---------------------------------------------------------------------- the API

class FarmHistoryPublic(BaseModel):
    model_config = ConfigDict(extra="forbid")
    interval_s: float = Field(description="seconds between samples")
    started_at: float = Field(description="when this scheduler started (Unix seconds): queue depth, workers and "
                                          "failures before it are null (the jobs done are read from the attempts)")
    t: list[float] = Field(description="each sample's time (Unix seconds), oldest first, the last hour")
    queued: list[int | None] = Field(description="jobs waiting for a worker")
    leased: list[int | None] = Field(description="jobs leased to a worker")
    workers_online: list[int | None] = Field(description="workers seen within a lease")
    done: list[int] = Field(description="jobs that finished in the interval ending at t")
    failed: list[int | None] = Field(description="attempts that failed in the interval ending at t (retried or "
                                                 "failed for good)")


router = APIRouter(prefix=API, tags=["farm"])


@router.get("/farm/history", response_model=FarmHistoryPublic, operation_id="farmHistory",
            responses=errors(401, 403, 422, e403="the workers' registration token (it only registers)"))
async def farm_history(request: Request, _: ViewAuth,
                       since: Annotated[float, Query(description="only samples after this Unix time")] = 0.0,
                       ) -> FarmHistoryPublic:
    """The farm's last hour, one sample every 10 s: queue depth, jobs leased, workers online,
    jobs done and failed attempts per interval (docs/dashboard.md)."""
    h: FarmHistory | None = getattr(request.app.state, "history", None)  # None: no background tasks (tests)
    rows = [x for x in h.samples if x.t > since] if h is not None else []
    interval, started = (h.interval_s, h.started_at) if h is not None else (INTERVAL_S, 0.0)
    return FarmHistoryPublic(interval_s=interval, started_at=started, t=[round(x.t, 3) for x in rows],
                             queued=[x.queued for x in rows], leased=[x.leased for x in rows],
                             workers_online=[x.workers for x in rows], done=[x.done for x in rows],
                             failed=[x.failed for x in rows])
