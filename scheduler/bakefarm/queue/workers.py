"""Workers: registration, session tokens, sign-off, and the state the farm shows of each."""

from __future__ import annotations

import secrets

from sqlalchemy import insert, select, update
from sqlalchemy.engine import Connection

from ..states import AttemptOutcome, JobState, WorkerState
from .base import FarmBase, _new_id, token_hash
from .sql import BB, J, W, X, _exec

__all__ = ["WorkerOps"]


class WorkerOps(FarmBase):
    def register_worker(self, name: str, hostname: str, version: str, threads: int) -> tuple[str, str]:
        """A new worker; returns (worker_id, session_token).  Only the token's hash is stored."""
        worker_id = _new_id()
        token = secrets.token_urlsafe(32)
        th = token_hash(token)
        now = self.clock()

        def tx(conn, events):
            conn.execute(insert(W).values(id=worker_id, name=name, hostname=hostname, version=version,
                                          threads=threads, token_hash=th, registered_at=now,
                                          last_seen=now, signed_off=False))
            events.append(("worker_registered", {"worker_id": worker_id, "name": name,
                                                 "hostname": hostname, "version": version}))

        self._tx(tx)
        with self._lock:
            self._tokens[th] = worker_id
        return worker_id, token

    def worker_for_token(self, token: str) -> str | None:
        """The worker a session token belongs to (None if unknown or signed off)."""
        th = token_hash(token)
        with self._lock:
            wid = self._tokens.get(th)
        if wid is not None:
            return wid
        with self.engine.connect() as conn:
            row = conn.execute(select(W.c.id).where(W.c.token_hash == th, W.c.signed_off.is_(False))).first()
        if row is None:
            return None
        with self._lock:
            self._tokens[th] = row.id
        return row.id

    def _touch(self, conn: Connection, worker_id: str, now: float) -> None:
        if now - self._seen.get(worker_id, 0.0) >= self._touch_every:
            _exec(conn, "touch", {"now": now, "w": worker_id})
            self._seen[worker_id] = now

    def sign_off(self, worker_id: str) -> int:
        """The worker leaves: its leases go back to the queue at once (not counted as failures)."""
        now = self.clock()

        def tx(conn, events):
            rows = conn.execute(select(J).where(J.c.worker_id == worker_id, J.c.state == JobState.LEASED)).all()
            for job in rows:
                self._end_attempt(conn, events, job, AttemptOutcome.RELEASED, "worker signed off", now)
            conn.execute(update(W).where(W.c.id == worker_id).values(signed_off=True, last_seen=now))
            events.append(("worker_signed_off", {"worker_id": worker_id, "released": len(rows)}))
            return len(rows)

        n = self._tx(tx)
        with self._lock:
            for k in [k for k, v in self._tokens.items() if v == worker_id]:
                del self._tokens[k]
        return n

    def worker_state(self, signed_off: bool, last_seen: float, busy: bool, now: float) -> WorkerState:
        """signed_off | lost (not seen for more than a lease: its lease would have expired) |
        busy (holds a lease) | online."""
        if signed_off:
            return WorkerState.SIGNED_OFF
        if now - last_seen > self.config.lease_seconds:
            return WorkerState.LOST
        return WorkerState.BUSY if busy else WorkerState.ONLINE

    def list_workers(self) -> list[dict]:
        now = self.clock()
        with self.engine.connect() as conn:
            rows = [dict(r._mapping) for r in conn.execute(select(W).order_by(W.c.registered_at))]
            busy = dict(conn.execute(select(J.c.worker_id, J.c.name).where(J.c.state == JobState.LEASED)).all())
            blocked, excluded = self._blocklists(conn)
        for r in rows:
            r["blocklisted_bakes"] = blocked.get(r["id"], [])
            r["excluded_jobs"] = excluded.get(r["id"], [])
            r.pop("token_hash", None)
            r["job_id"] = busy.get(r["id"])
            r["state"] = self.worker_state(r["signed_off"], r["last_seen"], r["job_id"] is not None, now)
            r["online"] = r["state"] in (WorkerState.ONLINE, WorkerState.BUSY)
        return rows

    #: excluded jobs listed per worker (the ones still to bake; a long-lived farm has many more)
    EXCLUDED_SHOWN = 50

    def _blocklists(self, conn: Connection) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
        """What keeps each worker off work: the bakes it is blocklisted on (``bake_blocks``) and
        the jobs still queued or leased that it may never get again (``job_exclusions``)."""
        blocked: dict[str, list[str]] = {}
        for wid, bid in conn.execute(select(BB.c.worker_id, BB.c.bake_id).order_by(BB.c.created_at)):
            blocked.setdefault(wid, []).append(bid)
        excluded: dict[str, list[str]] = {}
        q = (select(X.c.worker_id, J.c.name).join(J, J.c.id == X.c.job_id)
             .where(J.c.state.in_((JobState.QUEUED, JobState.LEASED))).order_by(J.c.id))
        for wid, name in conn.execute(q):
            lst = excluded.setdefault(wid, [])
            if len(lst) < self.EXCLUDED_SHOWN:
                lst.append(name)
        return blocked, excluded

