"""Leases: lease a job, heartbeat, release, record a result (also a late one), report a
failure, and how an attempt ends (requeue, exclude the worker, or fail the job)."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from sqlalchemy import func, insert, select, update

from ..states import ACTIVE_BAKE_STATES, BAKE_TRANSITIONS, JOB_TRANSITIONS, AttemptOutcome, BakeState, JobState
from .base import FarmBase, LeaseGrant, _new_id
from .errors import Conflict, FarmError, Forbidden, NotFound, _Deferred
from .sql import BB, EXCLUDING_OUTCOMES, FAILURE_OUTCOMES, A, B, J, X, _all, _exec, _one

__all__ = ["LeaseOps"]

BS, JS, Outcome = BakeState, JobState, AttemptOutcome


class LeaseOps(FarmBase):
    def lease(self, worker_id: str) -> LeaseGrant | None:
        """The next job for this worker, or None when there is none it may take.  Expired
        leases are put back first, in the same transaction."""
        now = self.clock()
        self._check_outage(now)
        expiry = now + self.config.lease_seconds
        if self._pg:  # one round trip (docs/farm.md); expired leases first: the transaction below
            grant = self._lease_one_statement(worker_id, now, expiry)
            if grant is not False:
                return grant

        def tx(conn, events):
            if _one(conn, "expired_one", {"now": now}) is not None:
                for job in _all(conn, "expired_all", {"now": now}):
                    self._end_attempt(conn, events, job, Outcome.EXPIRED, "lease expired", now)
            self._touch(conn, worker_id, now)
            for bake in _all(conn, "candidates", {"w": worker_id}):
                # one statement takes the bake's next job (on PostgreSQL one no concurrent lease
                # holds, and the attempt too; SQLite has one writer at a time)
                lease_id = _new_id()
                job = _one(conn, "take_pg" if self._pg else "take", {"b": bake.id, "w": worker_id, "l": lease_id,
                                                                    "e": expiry, "now": now})
                if job is None:
                    continue
                if not self._pg:
                    _exec(conn, "attempt", {"l": lease_id, "j": job.id, "b": bake.id, "w": worker_id, "now": now})
                return self._granted(conn, events, bake, job, worker_id, lease_id, expiry, now)
            return None

        # PostgreSQL: the lease commits without waiting for its WAL flush (the `fast` connection,
        # synchronous_commit off): the advance below holds its bake's row lock until the commit,
        # and a flush takes about 5 ms here, so every lease of a bake queued behind the last one's
        # flush.  It stays atomic and survives a crash of the scheduler; only a crash of
        # PostgreSQL itself can lose its last fraction of a second of leases: the queue then still
        # holds those jobs as queued, and the workers' calls on the lost leases answer 404.
        return self._tx(tx, fast=True)

    def _lease_one_statement(self, worker_id: str, now: float, expiry: float) -> LeaseGrant | None | bool:
        """PostgreSQL: the lease as one statement in autocommit (sql.py, lease_pg); False when a
        lease has expired (the transaction puts it back first).  Committed without waiting for
        the WAL flush, as the transaction's lease (the `fast` connection)."""
        lease_id = _new_id()
        touch = now - self._seen.get(worker_id, 0.0) >= self._touch_every
        rows = self._autocommit("lease_pg", {"w": worker_id, "l": lease_id, "e": expiry, "now": now,
                                             "touch": touch}, rows=True)
        if touch:
            self._seen[worker_id] = now
        if not rows:
            return None
        job = rows[0]
        if job.expired:
            return False
        self._emit([("leased", {"job_id": job.name, "job": job.id, "bake_id": job.bake_id, "worker_id": worker_id,
                                "lease_id": lease_id})])
        return LeaseGrant(lease_id, expiry, job.id, job.bake_id, json.loads(job.doc))

    def _granted(self, conn, events, bake, job, worker_id: str, lease_id: str, expiry: float,
                 now: float) -> LeaseGrant:
        self._advance(conn, bake, now)
        events.append(("leased", {"job_id": job.name, "job": job.id, "bake_id": bake.id,
                                  "worker_id": worker_id, "lease_id": lease_id}))
        return LeaseGrant(lease_id, expiry, job.id, bake.id, json.loads(job.doc))

    @staticmethod
    def _advance(conn, bake, now: float, k: int = 1) -> None:
        """Stride scheduling: the leased bake's fair-share entity moves on by 1 / priority in
        virtual time per job leased (``k``: a batch lease) -- the bake itself, or for an
        artist's bake all of that artist's active bakes (two artists so interleave lease by
        lease, however many bakes each has queued)."""
        d = k / bake.priority
        if bake.submitted_by is not None:
            _exec(conn, "advance_artist", {"d": d, "a": bake.submitted_by})
            if bake.state == BS.QUEUED:
                _exec(conn, "start_only", {"b": bake.id, "now": now})
        elif bake.state == BS.QUEUED:
            _exec(conn, "start", {"d": d, "b": bake.id, "now": now})
        else:
            _exec(conn, "advance", {"d": d, "b": bake.id})

    def _lease_row(self, conn, lease_id: str, worker_id: str | None):
        job = _one(conn, "lease_row", {"l": lease_id})
        if job is None:
            raise NotFound(f"no lease {lease_id}", "lease_id")
        if worker_id is not None and job.att_worker_id != worker_id:
            raise Forbidden(f"lease {lease_id} belongs to another worker", "lease_id")
        return job.att_worker_id, job

    def release(self, worker_id: str, lease_id: str, why: str = "released") -> None:
        """Put a lease's job back at once, not counted as a failure (e.g. the long poll's
        client went away before it got its lease)."""
        now = self.clock()

        def tx(conn, events):
            _, job = self._lease_row(conn, lease_id, worker_id)
            if job.lease_id == lease_id and job.state == JS.LEASED:
                self._end_attempt(conn, events, job, Outcome.RELEASED, why, now)

        self._tx(tx)

    def heartbeat(self, worker_id: str, lease_id: str, done: int, total: int) -> tuple[str, float | None]:
        """Extend a lease; returns (action, lease_expiry).  Conflict when the lease is lost."""
        now = self.clock()
        self._check_outage(now)
        expiry = now + self.config.lease_seconds
        # the common case -- the worker's own lease, held, not expired, its last_seen fresh -- is
        # one statement; anything else (and every _touch_every seconds) the transaction below
        # decides, with its answers and transitions
        if now - self._seen.get(worker_id, 0.0) < self._touch_every and self._autocommit("beat", {
                "e": expiry, "d": max(0, int(done)), "t": max(0, int(total)), "l": lease_id, "w": worker_id,
                "now": now}) == 1:
            return "continue", expiry

        def tx(conn, events):
            att, job = self._lease_row(conn, lease_id, worker_id)
            self._touch(conn, worker_id, now)
            if job.lease_id != lease_id or job.state not in (JS.LEASED, JS.CANCELLED):
                raise Conflict(f"lease {lease_id} is no longer held (job {job.name} is {job.state})", "lease_id")
            if job.state == JS.CANCELLED:
                return "abort", None
            if job.lease_expiry is not None and job.lease_expiry < now:
                self._end_attempt(conn, events, job, Outcome.EXPIRED, "lease expired", now)
                raise _Deferred(Conflict(f"lease {lease_id} expired", "lease_id"))
            _exec(conn, "extend", {"e": expiry, "d": max(0, int(done)), "t": max(0, int(total)), "id": job.id})
            return "continue", expiry

        # PostgreSQL: no wait for the WAL flush (see lease); an extension lost to a crash of the
        # database is given again by the restart grace
        return self._run_deferred(tx, fast=True)

    def lease_info(self, lease_id: str, worker_id: str | None = None) -> dict:
        """A lease and its job, as the result endpoint sees them."""
        with self.engine.connect() as conn:
            att, job = self._lease_row(conn, lease_id, worker_id)
        held = job.lease_id == lease_id and job.state == JS.LEASED
        return {"lease_id": lease_id, "worker_id": att, "job": job.id, "job_id": job.name,
                "bake_id": job.bake_id, "state": job.state, "held": held, "product": job.product,
                "level": job.level, "width": job.tile_w, "height": job.tile_h,
                "result_sha256": job.result_sha256, "expired": held and (job.lease_expiry or 0) < self.clock()}

    def complete(self, worker_id: str, lease_id: str, sha256: str, size: int,
                 check: Callable[[Any], None] | None = None) -> tuple[str, str | None]:
        """Record a result.  Returns ("created" | "identical", bake_id if the bake's last job
        just finished).  Conflict when the lease is lost and the hash differs.  ``check(job)``
        runs first while the lease is held (verify and store the upload); whatever it raises
        leaves everything as it was.

        A late upload on a lease that expired while its job stayed queued (nobody leased it
        again) is a valid result too: it is recorded (the expiry then counts as no failure)."""
        now = self.clock()
        self._check_outage(now)
        # PostgreSQL: no lock on the bake in every result's transaction (it held every upload of
        # a bake in line behind the previous one's WAL flush).  The lock is taken when this
        # transaction sees no other job of the bake unfinished; near the end (a few left, which
        # concurrent uploads may be finishing right now) the completion is checked again after
        # the commit, where the last of concurrent uploads sees every job done.  (Far from the
        # end nothing is checked; were 33 jobs to finish during this one transaction, the sweep
        # would finish the bake.)

        def finish(conn, events, bake_id: str) -> str | None:
            if self._pg:
                left = _one(conn, "unfinished_n", {"b": bake_id}).n
                if left == 0:
                    return self._finish_if_complete(conn, events, bake_id, now)
                if left < 33:
                    bakes.append(bake_id)
                return None
            return self._finish_if_complete(conn, events, bake_id, now)

        def tx(conn, events):
            bakes.clear()
            att, job = self._lease_row(conn, lease_id, worker_id)
            self._touch(conn, att, now)
            held = job.lease_id == lease_id and job.state == JS.LEASED
            if held and job.lease_expiry is not None and job.lease_expiry < now:
                self._end_attempt(conn, events, job, Outcome.EXPIRED, "lease expired before the upload", now)
                held = False
                att, job = self._lease_row(conn, lease_id, None)
            if not held and job.state == JS.QUEUED and job.att_outcome == Outcome.EXPIRED:
                out = self._complete_late(conn, events, job, worker_id, lease_id, sha256, size, check, now)
                return out[0], finish(conn, events, job.bake_id)
            if not held:
                if job.state == JS.DONE and job.result_sha256 == sha256:
                    events.append(("result_identical", {"job_id": job.name, "bake_id": job.bake_id,
                                                        "worker_id": worker_id, "lease_id": lease_id}))
                    return "identical", None
                raise _Deferred(Conflict(
                    f"lease {lease_id} is no longer held (job {job.name} is {job.state}"
                    + (", its recorded result differs" if job.result_sha256 else "") + ")", "lease_id"))
            if check is not None:
                check(job)
            seconds = now - (job.leased_at or now)
            pd = job.progress_total or job.tile_h
            done = {"sha": sha256, "size": size, "sec": seconds, "pd": pd, "id": job.id, "now": now, "l": lease_id}
            if self._pg:
                _exec(conn, "done_pg", done)
            else:
                _exec(conn, "done", done)
                _exec(conn, "attempt_done", done)
            events.append(("done", {"job_id": job.name, "bake_id": job.bake_id, "worker_id": worker_id,
                                    "lease_id": lease_id, "sha256": sha256, "seconds": seconds}))
            return "created", finish(conn, events, job.bake_id)

        bakes: list[str] = []
        if self._pg:
            done = self._complete_one_statement(worker_id, lease_id, sha256, size, check, now)
            if done is not None:
                return done
        outcome, assemble = self._run_deferred(tx)
        for bake_id in bakes:
            assemble = self.finish_bake(bake_id)
        return outcome, assemble

    def _complete_one_statement(self, worker_id: str, lease_id: str, sha256: str, size: int, check,
                                now: float) -> tuple[str, str | None] | None:
        """PostgreSQL: the result of a held, unexpired lease in two round trips instead of five:
        the lease read (autocommit), ``check``, then one statement (sql.py, done_one_pg) that
        records it only if the lease is still held and unexpired.  None: anything else (not
        held, expired, a late result): the transaction decides, as before."""
        conn = self._connection(False)
        raw = conn.connection.dbapi_connection
        try:
            raw.autocommit = True
            try:
                _, job = self._lease_row(conn, lease_id, worker_id)
            finally:
                raw.autocommit = False
        except FarmError:
            raise
        except BaseException:
            conn.invalidate()
            self._local.conn = None
            raise
        if job.lease_id != lease_id or job.state != JS.LEASED or (job.lease_expiry or 0.0) < now:
            return None
        if check is not None:
            check(job)
        seconds = now - (job.leased_at or now)
        pd = job.progress_total or job.tile_h
        touch = now - self._seen.get(worker_id, 0.0) >= self._touch_every
        got = self._autocommit("done_one_pg", {"sha": sha256, "size": size, "sec": seconds, "pd": pd, "id": job.id,
                                               "now": now, "l": lease_id, "w": worker_id, "b": job.bake_id,
                                               "touch": touch}, rows=True, fast=False)[0]
        if not got.got:
            return None  # lost meanwhile: the transaction finds out how
        if touch:
            self._seen[worker_id] = now
        self._emit([("done", {"job_id": job.name, "bake_id": job.bake_id, "worker_id": worker_id,
                              "lease_id": lease_id, "sha256": sha256, "seconds": seconds})])
        return "created", (self.finish_bake(job.bake_id) if got.n < 33 else None)

    def finish_bake(self, bake_id: str) -> str | None:
        """Move the bake on if its every job is done (after the commit that did the last one);
        returns the bake id to assemble.  The lock on the bake is taken only then."""
        now = self.clock()

        def tx(conn, events):
            if _one(conn, "unfinished", {"b": bake_id}) is not None:
                return None
            return self._finish_if_complete(conn, events, bake_id, now)

        # a read, and rarely the bake's step on; lost to a crash of PostgreSQL, the sweep redoes it
        return self._tx(tx, fast=True)

    def _complete_late(self, conn, events, job, worker_id: str, lease_id: str, sha256: str, size: int,
                       check, now: float) -> tuple[str, str | None]:
        """Record the result of an expired lease whose job is still queued."""
        if check is not None:
            check(job)
        got = conn.execute(update(J).where(J.c.id == job.id, J.c.state == JS.QUEUED).values(
            state=JOB_TRANSITIONS.check(JS.QUEUED, JS.DONE), result_sha256=sha256, result_size=size, seconds=None,
            lease_expiry=None,
            progress_done=job.tile_h, progress_total=job.tile_h, failures=max(job.failures - 1, 0))).rowcount
        if got != 1:  # pragma: no cover - the state was read in this transaction
            raise _Deferred(Conflict(f"lease {lease_id} is no longer held (job {job.name})", "lease_id"))
        conn.execute(update(A).where(A.c.lease_id == lease_id).values(
            outcome=Outcome.DONE, ended_at=now, message="late upload after the lease expired; recorded"))
        events.append(("done", {"job_id": job.name, "bake_id": job.bake_id, "worker_id": worker_id,
                                "lease_id": lease_id, "sha256": sha256, "seconds": None, "late": True}))
        return "created", None

    def _finish_if_complete(self, conn, events, bake_id: str, now: float) -> str | None:
        """The bake's last job is done: assembling (or done); returns the bake id to assemble."""
        lock = "bake_lock_pg" if conn.dialect.name == "postgresql" else "bake_lock"
        bake = _one(conn, lock, {"b": bake_id})
        if bake.state in ACTIVE_BAKE_STATES and _one(conn, "unfinished", {"b": bake_id}) is None:
            state = BAKE_TRANSITIONS.check(bake.state, BS.ASSEMBLING if bake.assemble else BS.DONE)
            vals: dict[str, Any] = {"state": state}
            if state == BS.DONE:
                vals["finished_at"] = now
            conn.execute(update(B).where(B.c.id == bake_id).values(**vals))
            events.append(("bake_" + state, {"bake_id": bake_id}))
            return bake_id if state == BS.ASSEMBLING else None
        return None

    def fail(self, worker_id: str, lease_id: str, message: str, *, bad_input: bool = False,
             outcome: AttemptOutcome | str = AttemptOutcome.FAILED) -> JobState:
        """The worker reports failure (or its upload was rejected: ``outcome="rejected"``).
        Returns the job's new state.  Conflict when the lease is no longer held."""
        now = self.clock()
        outcome = AttemptOutcome(outcome)
        if outcome not in (Outcome.FAILED, Outcome.REJECTED):
            raise ValueError(outcome)

        def tx(conn, events):
            att, job = self._lease_row(conn, lease_id, worker_id)
            self._touch(conn, att, now)
            if job.lease_id != lease_id or job.state != JS.LEASED:
                raise Conflict(f"lease {lease_id} is no longer held (job {job.name} is {job.state})", "lease_id")
            text = ("bad input: " if bad_input else "") + (message or "(no message)")
            return self._end_attempt(conn, events, job, Outcome.BAD_INPUT if bad_input else outcome, text, now)

        return self._tx(tx)

    def _end_attempt(self, conn, events, job, outcome: AttemptOutcome, message: str, now: float) -> JobState:
        """End the job's current lease with ``outcome``; requeue, or fail it (bad input, at
        max_attempts, or when no online worker may take it any more).  Returns its state."""
        lease_id, worker_id = job.lease_id, job.worker_id
        cond = [J.c.id == job.id, J.c.lease_id == lease_id, J.c.state == JS.LEASED]
        if outcome == Outcome.EXPIRED:  # a concurrent outage grace may have extended it meanwhile
            cond.append(J.c.lease_expiry < now)
        got = conn.execute(update(J).where(*cond).values(state=JOB_TRANSITIONS.check(JS.LEASED, JS.QUEUED),
                                                         lease_id=None, worker_id=None,
                                                         lease_expiry=None, progress_done=0,
                                                         progress_total=0)).rowcount
        if got != 1:
            return job.state
        conn.execute(update(A).where(A.c.lease_id == lease_id).values(outcome=outcome, ended_at=now,
                                                                      message=message))
        fields = {"job_id": job.name, "bake_id": job.bake_id, "worker_id": worker_id, "lease_id": lease_id,
                  "outcome": outcome, "message": message}
        if outcome not in FAILURE_OUTCOMES:
            events.append(("released", fields))
            return JS.QUEUED
        failures = job.failures + 1
        conn.execute(update(J).where(J.c.id == job.id).values(failures=failures))
        if outcome == Outcome.BAD_INPUT:
            # deterministic: the same content-addressed inputs fail on every worker
            text = (f"{job.name} failed: {message} (worker {worker_id[:8]}; the inputs are content-addressed, "
                    "so it is not retried)")
            self._fail_job(conn, events, job.id, job.bake_id, text, now, fields)
            return JS.FAILED
        if outcome in EXCLUDING_OUTCOMES:
            self._exclude(conn, events, job, worker_id, now)
        if failures >= self.config.max_attempts:
            msgs = conn.execute(select(A.c.worker_id, A.c.outcome, A.c.message).where(
                A.c.job_id == job.id, A.c.outcome.in_(FAILURE_OUTCOMES)).order_by(A.c.started_at)).all()
            text = f"{job.name} failed after {failures} attempts: " + "; ".join(
                f"worker {m.worker_id[:8]} {m.outcome}: {m.message}" for m in msgs)
            self._fail_job(conn, events, job.id, job.bake_id, text, now, fields)
            return JS.FAILED
        events.append(("requeued", fields | {"failures": failures}))
        if outcome in EXCLUDING_OUTCOMES and self._fail_stuck(conn, events, now, job.bake_id):
            return conn.execute(select(J.c.state).where(J.c.id == job.id)).scalar()
        return JS.QUEUED

    def _exclude(self, conn, events, job, worker_id: str, now: float) -> None:
        """Keep the worker off the job; off the whole bake after ``blocklist_after`` such jobs."""
        if conn.execute(select(X.c.job_id).where(X.c.job_id == job.id, X.c.worker_id == worker_id)).first() is None:
            conn.execute(insert(X).values(job_id=job.id, worker_id=worker_id))
        n = conn.execute(select(func.count(func.distinct(A.c.job_id))).where(
            A.c.bake_id == job.bake_id, A.c.worker_id == worker_id, A.c.outcome.in_(EXCLUDING_OUTCOMES))).scalar()
        if n >= self.config.blocklist_after and conn.execute(select(BB.c.bake_id).where(
                BB.c.bake_id == job.bake_id, BB.c.worker_id == worker_id)).first() is None:
            conn.execute(insert(BB).values(bake_id=job.bake_id, worker_id=worker_id, created_at=now))
            events.append(("worker_blocklisted", {"bake_id": job.bake_id, "worker_id": worker_id,
                                                  "failed_jobs": n}))

