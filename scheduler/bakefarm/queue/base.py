"""The Farm's configuration, its plumbing (one transaction per call, events after commit) and
the plain values it returns.  :class:`bakefarm.queue.machine.Farm` puts the concepts together."""

from __future__ import annotations

import hashlib
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sqlalchemy.engine import Connection, Engine
from sqlalchemy.exc import IntegrityError

from ..states import AttemptOutcome, JobState
from .errors import FarmError, _Deferred
from .sql import _all, _exec

__all__ = ["FarmConfig", "LeaseGrant", "FarmBase", "token_hash"]


@dataclass(frozen=True)
class FarmConfig:
    lease_seconds: float = 30.0
    heartbeat_interval_s: float = 5.0
    max_attempts: int = 3
    blocklist_after: int = 3
    artist_priority: int = 10
    commit_priority: int = 1


@dataclass(frozen=True)
class LeaseGrant:
    lease_id: str
    lease_expiry: float
    job_id: int
    bake_id: str
    job: dict


_IDLE_S = 5.0  # PostgreSQL: a kept connection idle this long is checked out afresh (pinged)


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def _new_id() -> str:
    return secrets.token_hex(16)


class FarmBase:
    """The queue over one database (its state and transactions).  ``on_event(kind, fields)``
    sees every transition (after commit); ``on_queued()`` is called when jobs became leasable."""

    def __init__(self, engine: Engine, config: FarmConfig | None = None, *,
                 clock: Callable[[], float] = time.time,
                 on_event: Callable[[str, dict], None] | None = None,
                 on_queued: Callable[[], None] | None = None):
        self.engine = engine
        self.config = config or FarmConfig()
        self.clock = clock
        self.on_event = on_event or (lambda kind, fields: None)
        self.on_queued = on_queued or (lambda: None)
        self._tokens: dict[str, str] = {}
        self._seen: dict[str, float] = {}
        self._lock = threading.Lock()
        self._local = threading.local()
        self._pg = engine.url.get_backend_name() == "postgresql"
        # last_seen is written at most this often per worker (it must stay well inside the lease)
        self._touch_every = min(2.0, self.config.lease_seconds / 4.0)
        # Outage detection (the service's sweep): the time of the last sweep, and the gap
        # between sweeps that means the scheduler itself was away.  None: nobody sweeps
        # (tests with a controlled clock), so no gap is ever an outage.
        self._last_sweep: float | None = None
        self._outage_gap = self.config.lease_seconds
        # After a start or an outage the workers that were online when the scheduler went
        # away count as online for a lease (until then they had no chance to be seen again).
        self._quiet_until = 0.0
        self._presumed_online: frozenset[str] = frozenset()

    # ------------------------------------------------------------------ plumbing
    def _emit(self, events: list[tuple[str, dict]]) -> None:
        queued = False
        for kind, fields in events:
            if kind in ("requeued", "bake_created", "released"):
                queued = True
            try:
                self.on_event(kind, fields)
            except Exception:  # pragma: no cover - observers never break the queue
                pass
        if queued:
            self.on_queued()

    def _connection(self, fast: bool) -> Connection:
        """Each thread keeps its connection: no pool checkout (and on PostgreSQL no pre-ping
        round trip) per transaction.  PostgreSQL: a connection idle for ``_IDLE_S`` goes back
        to the pool and a fresh checkout pings the server (a restarted database is found there,
        not by a failed call); ``fast`` picks the thread's second connection, whose commits do
        not wait for the WAL flush (leases, heartbeats: see leases.py)."""
        name = "fast" if fast and self._pg else "conn"
        conn = getattr(self._local, name, None)
        now = time.monotonic()
        if conn is not None and self._pg and now - getattr(self._local, name + "_used", now) > _IDLE_S:
            if name == "fast":
                conn.invalidate()  # never back to the pool with its session setting
            conn.close()
            conn = None
        if conn is None or conn.closed or conn.invalidated:
            conn = self.engine.connect()
            if name == "fast":
                conn.exec_driver_sql("SET synchronous_commit TO OFF")
                conn.commit()
            setattr(self._local, name, conn)
        setattr(self._local, name + "_used", now)
        return conn

    def _autocommit(self, name: str, params: dict, *, rows: bool = False, fast: bool = True):
        """One hot-path statement as its own transaction, straight on the thread's DBAPI
        connection, by default the `fast` one (PostgreSQL: one round trip instead of BEGIN,
        statement, COMMIT; SQLite: no BEGIN IMMEDIATE and COMMIT calls).  Returns its rowcount,
        or with ``rows`` its rows."""
        conn = self._connection(fast)
        raw = conn.connection.dbapi_connection
        try:
            if self._pg:
                raw.autocommit = True  # a client-side switch: no round trip
            try:
                return _all(conn, name, params) if rows else _exec(conn, name, params)
            finally:
                if self._pg:
                    raw.autocommit = False
        except BaseException:
            conn.invalidate()
            setattr(self._local, "fast" if fast and self._pg else "conn", None)
            raise

    def _tx(self, fn, *args, retries: int = 5, fast: bool = False, **kw):
        """Run ``fn(conn, events, *args)`` in one transaction, emit its events after commit."""
        for attempt in range(retries):
            events: list[tuple[str, dict]] = []
            try:
                conn = self._connection(fast)
                try:
                    with conn.begin():
                        out = fn(conn, events, *args, **kw)
                except BaseException:
                    if conn.invalidated or conn.closed:
                        setattr(self._local, "fast" if fast and self._pg else "conn", None)
                    raise
            except IntegrityError:
                if attempt == retries - 1:
                    raise
                continue
            self._emit(events)
            return out
        raise RuntimeError("unreachable")  # pragma: no cover

    def _run_deferred(self, tx, fast: bool = False):
        """Run ``tx``; a _Deferred error commits the transaction's changes, then raises."""
        box: list[FarmError] = []

        def wrapped(conn, events):
            try:
                return tx(conn, events)
            except _Deferred as d:
                box.append(d.error)
                return None

        out = self._tx(wrapped, fast=fast)
        if box:
            raise box[0]
        return out

    # ------------------------------------------------------------------ across concepts
    # What one concept module uses of another (Farm puts them together; these only name the
    # dependencies: the concept's own method comes first in Farm's MRO).
    def _touch(self, conn: Connection, worker_id: str, now: float) -> None:  # workers
        raise NotImplementedError

    def _end_attempt(self, conn: Connection, events: list, job: Any, outcome: AttemptOutcome, message: str,
                     now: float) -> JobState:  # leases
        raise NotImplementedError

    def _fail_job(self, conn: Connection, events: list, job_id: int, bake_id: str, text: str, now: float,
                  fields: dict) -> bool:  # bakes
        raise NotImplementedError

    def _check_outage(self, now: float) -> None:  # sweeps
        raise NotImplementedError

    def _fail_stuck(self, conn: Connection, events: list, now: float, bake_id: str | None = None) -> int:  # sweeps
        raise NotImplementedError

    def finish_bake(self, bake_id: str) -> str | None:  # leases
        raise NotImplementedError

    def lease(self, worker_id: str) -> LeaseGrant | None:  # leases
        raise NotImplementedError

    def heartbeat(self, worker_id: str, lease_id: str, done: int, total: int) -> tuple[str, float | None]:  # leases
        raise NotImplementedError

    @staticmethod
    def _advance(conn: Connection, bake: Any, now: float, k: int = 1) -> None:  # leases
        raise NotImplementedError

    def bake(self, bake_id: str) -> dict:  # reads
        raise NotImplementedError

