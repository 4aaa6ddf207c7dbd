"""Batch leasing (issue 14): a worker takes several small jobs in one lease call and renews
several leases in one heartbeat.  Each job keeps its own lease -- owned, heartbeated, expired,
requeued and uploaded on its own -- so a batch changes only how many round trips a cycle costs,
never what a lease means.  The jobs' state changes are this package's statements (sql.py:
take_many, lease_many_pg, beat_many), checked against the same transitions."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

from ..states import AttemptOutcome
from .base import FarmBase, LeaseGrant
from .errors import FarmError
from .sql import _all

__all__ = ["BatchOps", "BeatAnswer", "MAX_BATCH"]

#: the most jobs one lease call may take (and leases one heartbeat may renew): a sane bound on
#: one answer's size; a batch is meant for jobs of a fraction of a second
MAX_BATCH = 32


@dataclass(frozen=True)
class BeatAnswer:
    """One lease's answer inside a batch heartbeat: ``status`` 200 (``action`` continue or
    abort), or the status the single heartbeat would answer (403, 404, 409) with ``detail``."""

    lease_id: str
    status: int
    action: str | None = None
    lease_expiry: float | None = None
    detail: str | None = None


class BatchOps(FarmBase):
    def lease_batch(self, worker_id: str, max_jobs: int) -> list[LeaseGrant]:
        """Up to ``max_jobs`` jobs for this worker, all of one bake (the next in fair share; its
        stride advances once per job), each its own lease, and no more than the bake's queued
        jobs over the workers online; [] when there is none it may take.
        Expired leases are put back first, as :meth:`lease` does.  One job: :meth:`lease`."""
        if not 1 <= max_jobs <= MAX_BATCH:
            raise ValueError(f"max_jobs must be 1..{MAX_BATCH}, not {max_jobs}")
        if max_jobs == 1:
            grant = self.lease(worker_id)
            return [] if grant is None else [grant]
        now = self.clock()
        self._check_outage(now)
        expiry = now + self.config.lease_seconds
        if self._pg:  # one statement in autocommit; an expired lease: the transaction below
            touch = now - self._seen.get(worker_id, 0.0) >= self._touch_every
            rows = self._autocommit("lease_many_pg", {"w": worker_id, "e": expiry, "now": now, "n": max_jobs,
                                                      "touch": touch, **self._share_params(now, max_jobs)},
                                    rows=True)
            if touch:
                self._seen[worker_id] = now
            if not any(r.expired for r in rows):
                return self._grants(rows, worker_id, expiry, None)

        def tx(conn, events):
            if _all(conn, "expired_one", {"now": now}):
                for job in _all(conn, "expired_all", {"now": now}):
                    self._end_attempt(conn, events, job, AttemptOutcome.EXPIRED, "lease expired", now)
            self._touch(conn, worker_id, now)
            for bake in _all(conn, "candidates", {"w": worker_id}):
                share = _all(conn, "batch_share", {"b": bake.id, **self._share_params(now, max_jobs)})[0]
                n = min(max_jobs, max(1, share.queued // max(1, share.online)))
                params = {"b": bake.id, "w": worker_id, "e": expiry, "now": now, "n": n}
                rows = [_Row(r.id, r.doc, r.name, r.seq, r.lease_id, bake.id)
                        for r in _all(conn, "take_many_pg" if self._pg else "take_many", params)]
                if not rows:
                    continue
                if not self._pg:
                    cur = conn.connection.dbapi_connection.cursor()
                    cur.executemany("INSERT INTO attempts (lease_id, job_id, bake_id, worker_id, started_at, message) "
                                    "VALUES (?, ?, ?, ?, ?, '')",
                                    [(r.lease_id, r.id, bake.id, worker_id, now) for r in rows])
                    cur.close()
                self._advance(conn, bake, now, len(rows))
                return self._grants(rows, worker_id, expiry, events)
            return []

        # PostgreSQL: the `fast` connection, as a single lease (leases.py)
        return self._tx(tx, fast=True)

    def _share_params(self, now: float, max_jobs: int) -> dict:
        """A batch takes at most its part of the bake's queued jobs among the workers online (seen
        within a lease, not signed off), at least one: at the end of a bake one worker must not
        hold the last jobs while the others wait.  Queued jobs are counted up to ``cap`` (enough
        for 256 workers asking for the most)."""
        return {"since": now - self.config.lease_seconds, "cap": max_jobs * 256}

    def _grants(self, rows, worker_id: str, expiry: float, events: list | None) -> list[LeaseGrant]:
        rows = sorted(rows, key=lambda r: r.seq)  # RETURNING's order is not the queue's
        out, fields = [], []
        for r in rows:
            fields.append(("leased", {"job_id": r.name, "job": r.id, "bake_id": r.bake_id, "worker_id": worker_id,
                                      "lease_id": r.lease_id}))
            out.append(LeaseGrant(r.lease_id, expiry, r.id, r.bake_id, json.loads(r.doc)))
        if events is None:
            self._emit(fields)
        else:
            events.extend(fields)
        return out

    def heartbeat_batch(self, worker_id: str, beats: Sequence[tuple[str, int, int]]) -> list[BeatAnswer]:
        """Extend each of the worker's leases ``(lease_id, done, total)``; one answer per lease,
        in order, each on its own (a lease lost answers 409 there and the others go on)."""
        if not 1 <= len(beats) <= MAX_BATCH:
            raise ValueError(f"a batch heartbeat names 1..{MAX_BATCH} leases, not {len(beats)}")
        now = self.clock()
        self._check_outage(now)
        expiry = now + self.config.lease_seconds
        items = json.dumps([{"l": lid, "d": max(0, int(d)), "t": max(0, int(t))} for lid, d, t in beats])
        # the common case -- every lease held and unexpired -- is one statement; last_seen is
        # written every _touch_every seconds, as the single heartbeat does
        extended = {r.lease_id for r in self._autocommit("beat_many_pg" if self._pg else "beat_many",
                                                         {"e": expiry, "w": worker_id, "now": now, "items": items},
                                                         rows=True)}
        if extended and now - self._seen.get(worker_id, 0.0) >= self._touch_every:
            self._autocommit("touch", {"now": now, "w": worker_id})
            self._seen[worker_id] = now
        out = []
        for lid, d, t in beats:
            if lid in extended:
                out.append(BeatAnswer(lid, 200, "continue", expiry))
                continue
            try:  # the single heartbeat's transaction says why (abort, lost, expired, not its own)
                action, exp = self.heartbeat(worker_id, lid, d, t)
            except FarmError as e:
                out.append(BeatAnswer(lid, e.status, None, None, str(e)))
            else:
                out.append(BeatAnswer(lid, 200, action, exp))
        return out


@dataclass(frozen=True)
class _Row:
    """A job a batch lease took (SQLite's statement does not return the bake)."""

    id: int
    doc: str
    name: str
    seq: int
    lease_id: str
    bake_id: str

