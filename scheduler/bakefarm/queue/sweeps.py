"""Sweeps: outage grace, lease expiry, and failing jobs that no online worker may take."""

from __future__ import annotations

from sqlalchemy import func, or_, select, update

from ..states import ACTIVE_BAKE_STATES, AttemptOutcome, JobState
from .base import FarmBase
from .sql import BB, EXCLUDING_OUTCOMES, WAITING_NO_WORKER, A, B, J, W, X, _all, _one

__all__ = ["SweepOps"]

JS = JobState


class SweepOps(FarmBase):
    def grace_leases(self, why: str = "the scheduler started", now: float | None = None, *,
                     sweep_period: float | None = None) -> int:
        """The scheduler was away (it starts, or its sweep stalled longer than a lease): extend
        every live lease to at least now + lease_seconds, so that workers that kept baking
        through the outage keep their leases.  Returns how many leases were extended.
        ``sweep_period``: the caller sweeps every that many seconds from now on -- outage
        detection starts now (a stop before the first sweep is an outage too)."""
        now = self.clock() if now is None else now
        if sweep_period is not None:
            self._outage_gap = max(self.config.lease_seconds, 3.0 * sweep_period)
            self._last_sweep = now
        expiry = now + self.config.lease_seconds

        def tx(conn, events):
            n = conn.execute(update(J).where(J.c.state == JS.LEASED, J.c.lease_expiry < expiry)
                             .values(lease_expiry=expiry)).rowcount
            events.append(("leases_extended", {"leases": n, "detail": why}))
            return n

        n = self._tx(tx)
        with self.engine.connect() as conn:
            seen = conn.execute(select(W.c.id, W.c.last_seen).where(W.c.signed_off.is_(False))).all()
        last = max((r.last_seen for r in seen), default=0.0)
        self._presumed_online = frozenset(r.id for r in seen if r.last_seen >= last - self.config.lease_seconds)
        self._quiet_until = max(self._quiet_until, expiry)
        return n

    def _check_outage(self, now: float) -> None:
        """A gap since the last sweep longer than the lease means the scheduler itself was
        stopped: grace every lease before anything expires them."""
        last = self._last_sweep
        if last is not None and now - last > self._outage_gap:
            self.grace_leases(f"no lease sweep for {now - last:.1f} s (the scheduler was stopped)", now)
            self._last_sweep = max(now, self._last_sweep or now)

    def sweep(self, period: float | None = None, now: float | None = None) -> dict:
        """The service's periodic task (every ``period`` seconds): grace leases after an
        outage, expire the rest, fail jobs no online worker may take.  Returns counts."""
        now = self.clock() if now is None else now
        if period is not None:
            self._outage_gap = max(self.config.lease_seconds, 3.0 * period)
        self._check_outage(now)
        self._last_sweep = now
        out = {"expired": self.expire_leases(now), "failed": self.fail_unrunnable(now)}
        if self.engine.dialect.name == "postgresql":
            self.finish_complete_bakes()
        return out

    def finish_complete_bakes(self) -> int:
        """Move on the active bakes whose every job is done.  On PostgreSQL a result's commit and
        its bake's completion are two transactions (leases.py); a scheduler killed between the two
        leaves such a bake, and the next sweep finishes it.  Returns how many."""
        with self.engine.connect() as conn:
            ids = [r.id for r in _all(conn, "complete_bakes", {})]
        for bake_id in ids:
            self.finish_bake(bake_id)
        return len(ids)

    def expire_leases(self, now: float | None = None) -> int:
        """Put every job whose lease has expired back in the queue; returns how many."""
        now = self.clock() if now is None else now
        with self.engine.connect() as conn:
            first = _one(conn, "expired_one", {"now": now})
        if first is None:
            return 0

        def tx(conn, events):
            rows = _all(conn, "expired_all", {"now": now})
            for job in rows:
                self._end_attempt(conn, events, job, AttemptOutcome.EXPIRED, "lease expired", now)
            return len(rows)

        return self._tx(tx)

    # ------------------------------------------------------------------ no worker may take it
    def _online_workers(self, conn, now: float) -> dict[str, str]:
        """Workers that may still lease: not signed off, seen within a lease (id -> name); for
        a lease after a start or outage also those that were online when it began."""
        seen = W.c.last_seen >= now - self.config.lease_seconds
        if now < self._quiet_until and self._presumed_online:
            seen = or_(seen, W.c.id.in_(sorted(self._presumed_online)))
        rows = conn.execute(select(W.c.id, W.c.name).where(W.c.signed_off.is_(False), seen)).all()
        return {r.id: r.name for r in rows}

    def _stuck_jobs(self, conn, now: float, bake_id: str | None = None) -> list[tuple[int, str, str, str]]:
        """Queued jobs of active bakes that every online worker is excluded from or blocked on:
        [(job id, bake id, job name, why)], one per bake.  None while no worker is online (a
        worker can come)."""
        online = self._online_workers(conn, now)
        if not online:
            return []
        active = B.c.state.in_(ACTIVE_BAKE_STATES)
        q = select(BB.c.bake_id, BB.c.worker_id).join(B, B.c.id == BB.c.bake_id).where(active)
        if bake_id is not None:
            q = q.where(BB.c.bake_id == bake_id)
        blocked: dict[str, set[str]] = {}
        for r in conn.execute(q):
            blocked.setdefault(r.bake_id, set()).add(r.worker_id)
        candidates: dict[str, tuple[int, str, set[str]]] = {}  # bake -> (job id, name, excluded)
        for b, ws in blocked.items():  # every online worker is kept off the whole bake
            if online.keys() <= ws:
                first = conn.execute(select(J.c.id, J.c.name).where(J.c.bake_id == b, J.c.state == JS.QUEUED)
                                     .order_by(J.c.seq).limit(1)).first()
                if first is not None:
                    candidates[b] = (first.id, first.name, set())
        q = (select(J.c.id, J.c.bake_id, J.c.name, X.c.worker_id).join(X, X.c.job_id == J.c.id)
             .join(B, B.c.id == J.c.bake_id).where(J.c.state == JS.QUEUED, active).order_by(J.c.seq))
        if bake_id is not None:
            q = q.where(J.c.bake_id == bake_id)
        excluded: dict[int, tuple[str, str, set[str]]] = {}
        for r in conn.execute(q):
            excluded.setdefault(r.id, (r.bake_id, r.name, set()))[2].add(r.worker_id)
        for jid, (b, name, ws) in excluded.items():
            if b not in candidates and online.keys() <= ws | blocked.get(b, set()):
                candidates[b] = (jid, name, ws)
        out = []
        for b, (jid, name, ws) in candidates.items():
            out.append((jid, b, name, self._why_nobody(conn, online, b, jid, name, ws, blocked.get(b, set()))))
        return out

    def _why_nobody(self, conn, online: dict[str, str], bake_id: str, job_id: int, name: str,
                    excluded: set[str], blocked: set[str]) -> str:
        parts = []
        for wid, wname in sorted(online.items(), key=lambda kv: (kv[1], kv[0])):
            if wid in excluded:
                last = conn.execute(select(A.c.outcome, A.c.message).where(
                    A.c.job_id == job_id, A.c.worker_id == wid, A.c.outcome.in_(EXCLUDING_OUTCOMES))
                    .order_by(A.c.started_at.desc()).limit(1)).first()
                what = f"{last.outcome}: {last.message}" if last else "is excluded from it"
                parts.append(f"worker {wname} ({wid[:8]}) {what}")
            else:
                n = conn.execute(select(func.count(func.distinct(A.c.job_id))).where(
                    A.c.bake_id == bake_id, A.c.worker_id == wid, A.c.outcome.in_(EXCLUDING_OUTCOMES))).scalar()
                parts.append(f"worker {wname} ({wid[:8]}) is blocklisted on this bake ({n} failed jobs)")
        return (f"{name} failed: no worker may take it (every online worker is excluded from it or "
                f"blocklisted on its bake): " + "; ".join(parts))

    def _fail_stuck(self, conn, events, now: float, bake_id: str | None = None) -> int:
        n = 0
        for jid, b, name, why in self._stuck_jobs(conn, now, bake_id):
            fields = {"job_id": name, "bake_id": b, "outcome": "no_eligible_worker", "message": why}
            n += self._fail_job(conn, events, jid, b, why, now, fields)
        return n

    def fail_unrunnable(self, now: float | None = None) -> int:
        """Fail every queued job that no online worker may take (with its bake), and show
        ``waiting: no worker online`` on bakes with queued work while no worker is online.
        Returns how many jobs failed.  Reads first: a write transaction only when needed."""
        now = self.clock() if now is None else now
        with self.engine.connect() as conn:
            stuck = self._stuck_jobs(conn, now)
            online = bool(self._online_workers(conn, now))
            if online:
                mark = []
                clear = [r.id for r in conn.execute(select(B.c.id).where(B.c.message == WAITING_NO_WORKER))]
            else:
                clear = []
                mark = [r.id for r in conn.execute(select(B.c.id).where(
                    B.c.state.in_(ACTIVE_BAKE_STATES), B.c.message == "",
                    select(J.c.id).where(J.c.bake_id == B.c.id, J.c.state == JS.QUEUED).exists()))]
        if not (stuck or mark or clear):
            return 0

        def tx(conn, events):
            if mark:
                conn.execute(update(B).where(B.c.id.in_(mark), B.c.message == "")
                             .values(message=WAITING_NO_WORKER))
                events.extend(("bake_waiting", {"bake_id": b, "message": WAITING_NO_WORKER}) for b in mark)
            if clear:
                conn.execute(update(B).where(B.c.id.in_(clear), B.c.message == WAITING_NO_WORKER).values(message=""))
            return self._fail_stuck(conn, events, now) if stuck else 0

        return self._tx(tx)

