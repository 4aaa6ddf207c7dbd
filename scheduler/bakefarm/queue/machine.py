"""The job state machine: the one module that changes job and bake states.

Job states and the only transitions::

    queued --lease--> leased --result--> done
      ^                 |  \\--failure / rejected upload / lease expiry--> queued (or failed
      |                 |                                                   after max_attempts)
      +---release-------+  (sign-off: back at once, not counted)
    queued | leased --cancel--> cancelled        (the bake is cancelled or has failed)
    queued --supersede--> cancelled              (bakefarm.vcs: a newer commit changed the product;
                                                  leased jobs finish, their results are kept)

Bake states: queued -> running (first lease) -> assembling (every job done) -> done,
or failed (a job failed: its other jobs are cancelled) or cancelled.  A bake that is
not assembled by the farm (synthetic bakes of the benchmark) goes running -> done.

Rules (docs/protocol.md, docs/farm.md):

* A lease lasts ``lease_seconds`` from the last heartbeat.  Expired leases are put
  back by :meth:`Farm.sweep` (the service runs it every ``expiry_check_s``), which
  :meth:`Farm.lease` and :meth:`Farm.heartbeat` also apply first.
* An outage of the scheduler is never charged to a job or worker: on start
  (:meth:`Farm.grace_leases`) and after any gap between sweeps longer than the lease
  (the process was stopped), every live lease is extended to at least now +
  ``lease_seconds``.  A late upload on an expired lease whose job is still queued (not
  leased again) is recorded if it verifies: the job is done once.
* ``failures`` counts failed, rejected and expired attempts; at ``max_attempts`` the
  job fails with the collected messages.  A worker that failed a job or whose upload
  was rejected is never given that job again (``job_exclusions``); one that failed
  ``blocklist_after`` jobs of a bake is kept off that bake (``bake_blocks``).  An
  expired lease excludes nobody: it says the worker stopped, not that it cannot do
  the job.
* A ``bad_input`` failure fails the job and its bake at once with the worker's
  message: inputs are content-addressed, so every worker would fail the same way
  (no retry, no exclusion, no blocklist).
* A queued job that every online worker (not signed off, seen within
  ``lease_seconds``) is excluded from or blocked on fails at once, naming the workers
  and their failures (Flamenco's rule).  With no worker online a bake waits, with the
  message ``waiting: no worker online``.
* Fair share between bakes by stride scheduling: each lease advances its bake's
  virtual time ``vpass`` by ``1 / priority``, and the next lease goes to the bake with
  work and the smallest ``vpass``.  Artist bakes (default priority 10) so get ten
  leases for every one a commit bake (priority 1) gets, and commit bakes never
  starve.  A new bake starts at the smallest ``vpass`` of the active bakes, so it
  neither jumps ahead on old credit nor waits for a backlog.
* Every method is one database transaction; each returns plain values.  Concurrent
  callers are safe on PostgreSQL (conditional updates, row locks on the bake in
  job-then-bake order) and serialised by ``BEGIN IMMEDIATE`` on SQLite.
"""

from __future__ import annotations

import hashlib
import json
import re
import secrets
import threading
import time
from collections import namedtuple
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

from sqlalchemy import func, insert, or_, select, update
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.exc import IntegrityError

from .models import Attempt, Bake, BakeBlock, Job, JobExclusion, Worker

__all__ = ["Farm", "FarmConfig", "FarmError", "Conflict", "Forbidden", "NotFound", "Invalid",
           "LeaseGrant", "token_hash"]

W = Worker.__table__
B = Bake.__table__
J = Job.__table__
A = Attempt.__table__
X = JobExclusion.__table__
BB = BakeBlock.__table__

ACTIVE_BAKE_STATES = ("queued", "running")
# outcomes counted toward max_attempts
FAILURE_OUTCOMES = ("failed", "rejected", "expired", "bad_input")
# outcomes that keep the worker off the job (and count toward the bake's blocklist)
EXCLUDING_OUTCOMES = ("failed", "rejected")
WAITING_NO_WORKER = "waiting: no worker online"

# Hot paths (lease, heartbeat, result) as prepared text: building and cache-keying Core
# expressions costs more than the queries themselves.
_JOB_COLS = ", ".join(f"j.{c.name}" for c in J.c if c.name != "doc")
_Q = {
    "expired_one": ("SELECT id FROM jobs WHERE state = 'leased' AND lease_expiry < :now LIMIT 1"),
    "expired_all": (f"SELECT {_JOB_COLS} FROM jobs j WHERE j.state = 'leased' AND j.lease_expiry < :now"),
    "candidates": (
        "SELECT b.id, b.priority, b.state FROM bakes b WHERE b.state IN ('queued', 'running') "
        "AND EXISTS (SELECT 1 FROM jobs j WHERE j.bake_id = b.id AND j.state = 'queued' AND NOT EXISTS "
        "(SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id AND x.worker_id = :w)) "
        "AND NOT EXISTS (SELECT 1 FROM bake_blocks bb WHERE bb.bake_id = b.id AND bb.worker_id = :w) "
        "ORDER BY b.vpass, b.priority DESC, b.seq LIMIT 4"),
    "next_job": (
        "SELECT j.id, j.doc, j.name FROM jobs j WHERE j.bake_id = :b AND j.state = 'queued' AND NOT EXISTS "
        "(SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id AND x.worker_id = :w) ORDER BY j.seq LIMIT 1"),
    "claim": (
        "UPDATE jobs SET state = 'leased', lease_id = :l, worker_id = :w, lease_expiry = :e, leased_at = :now, "
        "leases = leases + 1, progress_done = 0, progress_total = 0 WHERE id = :id AND state = 'queued'"),
    "attempt": ("INSERT INTO attempts (lease_id, job_id, bake_id, worker_id, started_at, message) "
                    "VALUES (:l, :j, :b, :w, :now, '')"),
    "advance": ("UPDATE bakes SET vpass = vpass + :d WHERE id = :b"),
    "start": ("UPDATE bakes SET vpass = vpass + :d, state = 'running', started_at = :now WHERE id = :b"),
    "touch": ("UPDATE workers SET last_seen = :now WHERE id = :w"),
    "lease_row": (f"SELECT a.worker_id AS att_worker_id, a.outcome AS att_outcome, {_JOB_COLS} FROM attempts a "
                      "JOIN jobs j ON j.id = a.job_id WHERE a.lease_id = :l"),
    "extend": ("UPDATE jobs SET lease_expiry = :e, progress_done = :d, progress_total = :t WHERE id = :id"),
    "done": ("UPDATE jobs SET state = 'done', result_sha256 = :sha, result_size = :size, seconds = :sec, "
                 "lease_expiry = NULL, progress_done = :pd, progress_total = :pd WHERE id = :id"),
    "attempt_done": ("UPDATE attempts SET outcome = 'done', ended_at = :now WHERE lease_id = :l"),
    "bake_lock": ("SELECT state, assemble FROM bakes WHERE id = :b"),
    "bake_lock_pg": ("SELECT state, assemble FROM bakes WHERE id = :b FOR UPDATE"),
    "unfinished": ("SELECT 1 AS one FROM jobs WHERE bake_id = :b AND state != 'done' LIMIT 1"),
}


_PG_PARAM = re.compile(r"(?<![:\w]):(\w+)")
_ROW_TYPES: dict[tuple, type] = {}


def _sql(conn, name: str) -> str:
    q = _Q[name]
    return _PG_PARAM.sub(r"%(\1)s", q) if conn.dialect.name == "postgresql" else q


def _cursor(conn, name: str, params: dict):
    """Run a hot-path statement on the transaction's DBAPI connection (no SQLAlchemy
    statement machinery: that costs more than the query itself)."""
    cur = conn.connection.dbapi_connection.cursor()
    cur.execute(_sql(conn, name), params)
    return cur


def _rows(cur) -> list:
    if cur.description is None:
        return []
    cols = tuple(d[0] for d in cur.description)
    t = _ROW_TYPES.get(cols)
    if t is None:
        t = _ROW_TYPES[cols] = namedtuple("Row", cols, rename=True)
    return [t(*r) for r in cur.fetchall()]


def _one(conn, name: str, params: dict):
    rows = _rows(_cursor(conn, name, params))
    return rows[0] if rows else None


def _all(conn, name: str, params: dict) -> list:
    return _rows(_cursor(conn, name, params))


def _exec(conn, name: str, params: dict) -> int:
    cur = _cursor(conn, name, params)
    n = cur.rowcount
    cur.close()
    return n


class FarmError(Exception):
    """A request the state machine refuses; ``status`` is the HTTP answer."""

    status = 400

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


class NotFound(FarmError):
    status = 404


class Forbidden(FarmError):
    status = 403


class Conflict(FarmError):
    """The caller no longer holds the lease (or the bake is not in a state for it)."""

    status = 409


class Invalid(FarmError):
    status = 422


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


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def _new_id() -> str:
    return secrets.token_hex(16)


class Farm:
    """The queue over one database.  ``on_event(kind, fields)`` sees every transition
    (after commit); ``on_queued()`` is called when jobs became leasable."""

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
        self._keep_connections = engine.url.get_backend_name() == "sqlite"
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

    def _connection(self) -> Connection:
        """SQLite: each thread keeps one connection (no pool checkout per transaction)."""
        conn = getattr(self._local, "conn", None)
        if conn is None or conn.closed or conn.invalidated:
            conn = self._local.conn = self.engine.connect()
        return conn

    def _tx(self, fn, *args, retries: int = 5, **kw):
        """Run ``fn(conn, events, *args)`` in one transaction, emit its events after commit."""
        for attempt in range(retries):
            events: list[tuple[str, dict]] = []
            try:
                if self._keep_connections:
                    conn = self._connection()
                    try:
                        with conn.begin():
                            out = fn(conn, events, *args, **kw)
                    except BaseException:
                        if conn.invalidated:
                            self._local.conn = None
                        raise
                else:
                    with self.engine.begin() as conn:
                        out = fn(conn, events, *args, **kw)
            except IntegrityError:
                if attempt == retries - 1:
                    raise
                continue
            self._emit(events)
            return out
        raise RuntimeError("unreachable")  # pragma: no cover

    # ------------------------------------------------------------------ workers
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
            rows = conn.execute(select(J).where(J.c.worker_id == worker_id, J.c.state == "leased")).all()
            for job in rows:
                self._end_attempt(conn, events, job, "released", "worker signed off", now)
            conn.execute(update(W).where(W.c.id == worker_id).values(signed_off=True, last_seen=now))
            events.append(("worker_signed_off", {"worker_id": worker_id, "released": len(rows)}))
            return len(rows)

        n = self._tx(tx)
        with self._lock:
            for k in [k for k, v in self._tokens.items() if v == worker_id]:
                del self._tokens[k]
        return n

    # ------------------------------------------------------------------ bakes
    def find_bake(self, key: str) -> dict | None:
        """The newest bake with this key that is not failed or cancelled (dedupe)."""
        with self.engine.connect() as conn:
            row = conn.execute(select(B).where(B.c.key == key, B.c.state.not_in(("failed", "cancelled")))
                               .order_by(B.c.seq.desc()).limit(1)).first()
        return dict(row._mapping) if row else None

    def create_bake(self, *, zone: str, tod: str | None, product: str, quality: str,
                    source: str, jobs: Sequence[dict], key: str, source_ref: str = "",
                    priority: int | None = None, samples: int | None = None,
                    inputs: Iterable[dict] = (), assemble: bool = True) -> str:
        """Queue a bake and its jobs (protocol job documents, in order); returns its id."""
        if source not in ("commit", "artist"):
            raise Invalid(f"source must be commit or artist, got {source!r}", "source")
        if priority is None:
            priority = self.config.artist_priority if source == "artist" else self.config.commit_priority
        if priority < 1:
            raise Invalid("priority must be at least 1", "priority")
        if not jobs:
            raise Invalid("a bake needs at least one job", "jobs")
        bake_id = _new_id()
        now = self.clock()
        inputs_json = json.dumps(list(inputs), sort_keys=True)

        def tx(conn, events):
            seq = (conn.execute(select(func.max(B.c.seq))).scalar() or 0) + 1
            vmin = conn.execute(select(func.min(B.c.vpass)).where(B.c.state.in_(ACTIVE_BAKE_STATES))).scalar()
            conn.execute(insert(B).values(
                id=bake_id, seq=seq, key=key, zone=zone, tod=tod, product=product, quality=quality,
                samples=samples, source=source, source_ref=source_ref, priority=priority,
                vpass=float(vmin or 0.0), state="queued", inputs=inputs_json, job_count=len(jobs),
                created_at=now, message="", assemble=assemble))
            conn.execute(insert(J), [{
                "bake_id": bake_id, "seq": i, "name": str(doc["job_id"]), "product": str(doc["product"]),
                "level": int(doc["level"]), "tile_w": int(doc["tile"]["width"]),
                "tile_h": int(doc["tile"]["height"]), "doc": json.dumps(doc, sort_keys=True),
                "state": "queued", "leases": 0, "failures": 0, "progress_done": 0, "progress_total": 0,
                "message": "",
            } for i, doc in enumerate(jobs)])
            events.append(("bake_created", {"bake_id": bake_id, "zone": zone, "tod": tod,
                                            "product": product, "source": source, "priority": priority,
                                            "jobs": len(jobs)}))

        self._tx(tx)
        return bake_id

    def cancel_bake(self, bake_id: str) -> dict:
        now = self.clock()

        def tx(conn, events):
            bake = conn.execute(select(B).where(B.c.id == bake_id)).first()
            if bake is None:
                raise NotFound(f"no bake {bake_id}", "bake_id")
            if bake.state in ("done", "failed", "cancelled"):
                raise Conflict(f"bake {bake_id} is already {bake.state}", "bake_id")
            self._cancel_jobs(conn, events, bake_id, now, "bake cancelled")
            conn.execute(update(B).where(B.c.id == bake_id).values(state="cancelled", finished_at=now,
                                                                    message="cancelled"))
            events.append(("bake_cancelled", {"bake_id": bake_id}))

        self._tx(tx)
        return self.bake(bake_id)

    def supersede_bake(self, bake_id: str, message: str) -> dict:
        """A newer commit changed the bake's product (bakefarm.vcs): cancel its queued jobs, let
        its leased jobs finish (their results are recorded: kept as cache).  A bake with nothing
        queued any more is left to finish and be assembled -- a cache for the same inputs."""
        now = self.clock()

        def tx(conn, events):
            bake = conn.execute(select(B).where(B.c.id == bake_id).with_for_update()).first()
            if bake is None:
                raise NotFound(f"no bake {bake_id}", "bake_id")
            if bake.state not in ACTIVE_BAKE_STATES:
                return
            n = conn.execute(update(J).where(J.c.bake_id == bake_id, J.c.state == "queued")
                             .values(state="cancelled")).rowcount
            if n == 0:
                conn.execute(update(B).where(B.c.id == bake_id).values(
                    message=f"{message} (finishing: kept as cache)"))
                return
            conn.execute(update(B).where(B.c.id == bake_id).values(state="cancelled", finished_at=now,
                                                                    message=message))
            events.append(("bake_cancelled", {"bake_id": bake_id, "detail": message}))

        self._tx(tx)
        return self.bake(bake_id)

    def record_failed_bake(self, *, zone: str, tod: str | None, product: str, quality: str, source: str,
                           source_ref: str, message: str) -> str:
        """A bake that failed before it had jobs (its inputs do not validate): a ``failed`` row
        with the message, so that status shows it beside the others.  Returns its id."""
        bake_id = _new_id()
        now = self.clock()
        key = hashlib.sha256(f"failed\0{zone}\0{tod}\0{product}\0{source_ref}\0{bake_id}".encode()).hexdigest()

        def tx(conn, events):
            seq = (conn.execute(select(func.max(B.c.seq))).scalar() or 0) + 1
            conn.execute(insert(B).values(
                id=bake_id, seq=seq, key=key, zone=zone, tod=tod, product=product, quality=quality,
                samples=None, source=source, source_ref=source_ref, priority=1, vpass=0.0, state="failed",
                inputs="[]", job_count=0, created_at=now, finished_at=now, message=message, assemble=False))
            events.append(("bake_failed", {"bake_id": bake_id, "zone": zone, "tod": tod, "product": product,
                                           "source": source, "message": message}))

        self._tx(tx)
        return bake_id

    def _cancel_jobs(self, conn, events, bake_id: str, now: float, why: str) -> None:
        leased = conn.execute(select(J.c.id, J.c.lease_id, J.c.worker_id).where(
            J.c.bake_id == bake_id, J.c.state == "leased")).all()
        for j in leased:
            conn.execute(update(A).where(A.c.lease_id == j.lease_id, A.c.outcome.is_(None))
                         .values(outcome="cancelled", ended_at=now, message=why))
        # leased jobs keep lease_id/worker_id so that a heartbeat answers "abort"
        conn.execute(update(J).where(J.c.bake_id == bake_id, J.c.state.in_(("queued", "leased")))
                     .values(state="cancelled", lease_expiry=None))

    # ------------------------------------------------------------------ leases
    def lease(self, worker_id: str) -> LeaseGrant | None:
        """The next job for this worker, or None when there is none it may take.  Expired
        leases are put back first, in the same transaction."""
        now = self.clock()
        self._check_outage(now)
        expiry = now + self.config.lease_seconds

        def tx(conn, events):
            if _one(conn, "expired_one", {"now": now}) is not None:
                for job in _all(conn, "expired_all", {"now": now}):
                    self._end_attempt(conn, events, job, "expired", "lease expired", now)
            self._touch(conn, worker_id, now)
            for bake in _all(conn, "candidates", {"w": worker_id}):
                for _ in range(8):
                    job = _one(conn, "next_job", {"b": bake.id, "w": worker_id})
                    if job is None:
                        break
                    lease_id = _new_id()
                    got = _exec(conn, "claim", {"l": lease_id, "w": worker_id, "e": expiry, "now": now,
                                                "id": job.id})
                    if got != 1:
                        continue  # taken by a concurrent lease (PostgreSQL): try the next one
                    _exec(conn, "attempt", {"l": lease_id, "j": job.id, "b": bake.id, "w": worker_id, "now": now})
                    if bake.state == "queued":
                        _exec(conn, "start", {"d": 1.0 / bake.priority, "b": bake.id, "now": now})
                    else:
                        _exec(conn, "advance", {"d": 1.0 / bake.priority, "b": bake.id})
                    events.append(("leased", {"job_id": job.name, "job": job.id, "bake_id": bake.id,
                                              "worker_id": worker_id, "lease_id": lease_id}))
                    return LeaseGrant(lease_id, expiry, job.id, bake.id, json.loads(job.doc))
            return None

        return self._tx(tx)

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
            if job.lease_id == lease_id and job.state == "leased":
                self._end_attempt(conn, events, job, "released", why, now)

        self._tx(tx)

    def heartbeat(self, worker_id: str, lease_id: str, done: int, total: int) -> tuple[str, float | None]:
        """Extend a lease; returns (action, lease_expiry).  Conflict when the lease is lost."""
        now = self.clock()
        self._check_outage(now)

        def tx(conn, events):
            att, job = self._lease_row(conn, lease_id, worker_id)
            self._touch(conn, worker_id, now)
            if job.lease_id != lease_id or job.state not in ("leased", "cancelled"):
                raise Conflict(f"lease {lease_id} is no longer held (job {job.name} is {job.state})", "lease_id")
            if job.state == "cancelled":
                return "abort", None
            if job.lease_expiry is not None and job.lease_expiry < now:
                self._end_attempt(conn, events, job, "expired", "lease expired", now)
                raise _Deferred(Conflict(f"lease {lease_id} expired", "lease_id"))
            expiry = now + self.config.lease_seconds
            _exec(conn, "extend", {"e": expiry, "d": max(0, int(done)), "t": max(0, int(total)), "id": job.id})
            return "continue", expiry

        return self._run_deferred(tx)

    def _run_deferred(self, tx):
        """Run ``tx``; a _Deferred error commits the transaction's changes, then raises."""
        box: list[FarmError] = []

        def wrapped(conn, events):
            try:
                return tx(conn, events)
            except _Deferred as d:
                box.append(d.error)
                return None

        out = self._tx(wrapped)
        if box:
            raise box[0]
        return out

    def lease_info(self, lease_id: str, worker_id: str | None = None) -> dict:
        """A lease and its job, as the result endpoint sees them."""
        with self.engine.connect() as conn:
            att, job = self._lease_row(conn, lease_id, worker_id)
        held = job.lease_id == lease_id and job.state == "leased"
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

        def tx(conn, events):
            att, job = self._lease_row(conn, lease_id, worker_id)
            self._touch(conn, att, now)
            held = job.lease_id == lease_id and job.state == "leased"
            if held and job.lease_expiry is not None and job.lease_expiry < now:
                self._end_attempt(conn, events, job, "expired", "lease expired before the upload", now)
                held = False
                att, job = self._lease_row(conn, lease_id, None)
            if not held and job.state == "queued" and job.att_outcome == "expired":
                return self._complete_late(conn, events, job, worker_id, lease_id, sha256, size, check, now)
            if not held:
                if job.state == "done" and job.result_sha256 == sha256:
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
            _exec(conn, "done", {"sha": sha256, "size": size, "sec": seconds, "pd": pd, "id": job.id})
            _exec(conn, "attempt_done", {"now": now, "l": lease_id})
            events.append(("done", {"job_id": job.name, "bake_id": job.bake_id, "worker_id": worker_id,
                                    "lease_id": lease_id, "sha256": sha256, "seconds": seconds}))
            return "created", self._finish_if_complete(conn, events, job.bake_id, now)

        return self._run_deferred(tx)

    def _complete_late(self, conn, events, job, worker_id: str, lease_id: str, sha256: str, size: int,
                       check, now: float) -> tuple[str, str | None]:
        """Record the result of an expired lease whose job is still queued."""
        if check is not None:
            check(job)
        got = conn.execute(update(J).where(J.c.id == job.id, J.c.state == "queued").values(
            state="done", result_sha256=sha256, result_size=size, seconds=None, lease_expiry=None,
            progress_done=job.tile_h, progress_total=job.tile_h, failures=max(job.failures - 1, 0))).rowcount
        if got != 1:  # pragma: no cover - the state was read in this transaction
            raise _Deferred(Conflict(f"lease {lease_id} is no longer held (job {job.name})", "lease_id"))
        conn.execute(update(A).where(A.c.lease_id == lease_id).values(
            outcome="done", ended_at=now, message="late upload after the lease expired; recorded"))
        events.append(("done", {"job_id": job.name, "bake_id": job.bake_id, "worker_id": worker_id,
                                "lease_id": lease_id, "sha256": sha256, "seconds": None, "late": True}))
        return "created", self._finish_if_complete(conn, events, job.bake_id, now)

    def _finish_if_complete(self, conn, events, bake_id: str, now: float) -> str | None:
        """The bake's last job is done: assembling (or done); returns the bake id to assemble."""
        lock = "bake_lock_pg" if conn.dialect.name == "postgresql" else "bake_lock"
        bake = _one(conn, lock, {"b": bake_id})
        if bake.state in ACTIVE_BAKE_STATES and _one(conn, "unfinished", {"b": bake_id}) is None:
            state = "assembling" if bake.assemble else "done"
            vals: dict[str, Any] = {"state": state}
            if state == "done":
                vals["finished_at"] = now
            conn.execute(update(B).where(B.c.id == bake_id).values(**vals))
            events.append(("bake_" + state, {"bake_id": bake_id}))
            return bake_id if state == "assembling" else None
        return None

    def fail(self, worker_id: str, lease_id: str, message: str, *, bad_input: bool = False,
             outcome: str = "failed") -> str:
        """The worker reports failure (or its upload was rejected: ``outcome="rejected"``).
        Returns the job's new state.  Conflict when the lease is no longer held."""
        now = self.clock()
        if outcome not in ("failed", "rejected"):
            raise ValueError(outcome)

        def tx(conn, events):
            att, job = self._lease_row(conn, lease_id, worker_id)
            self._touch(conn, att, now)
            if job.lease_id != lease_id or job.state != "leased":
                raise Conflict(f"lease {lease_id} is no longer held (job {job.name} is {job.state})", "lease_id")
            text = ("bad input: " if bad_input else "") + (message or "(no message)")
            return self._end_attempt(conn, events, job, "bad_input" if bad_input else outcome, text, now)

        return self._tx(tx)

    # ------------------------------------------------------------------ outages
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
            n = conn.execute(update(J).where(J.c.state == "leased", J.c.lease_expiry < expiry)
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
        return {"expired": self.expire_leases(now), "failed": self.fail_unrunnable(now)}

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
                self._end_attempt(conn, events, job, "expired", "lease expired", now)
            return len(rows)

        return self._tx(tx)

    def _end_attempt(self, conn, events, job, outcome: str, message: str, now: float) -> str:
        """End the job's current lease with ``outcome``; requeue, or fail it (bad input, at
        max_attempts, or when no online worker may take it any more).  Returns its state."""
        lease_id, worker_id = job.lease_id, job.worker_id
        cond = [J.c.id == job.id, J.c.lease_id == lease_id, J.c.state == "leased"]
        if outcome == "expired":  # a concurrent outage grace may have extended it meanwhile
            cond.append(J.c.lease_expiry < now)
        got = conn.execute(update(J).where(*cond).values(state="queued", lease_id=None, worker_id=None,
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
            return "queued"
        failures = job.failures + 1
        conn.execute(update(J).where(J.c.id == job.id).values(failures=failures))
        if outcome == "bad_input":
            # deterministic: the same content-addressed inputs fail on every worker
            text = (f"{job.name} failed: {message} (worker {worker_id[:8]}; the inputs are content-addressed, "
                    "so it is not retried)")
            self._fail_job(conn, events, job.id, job.bake_id, text, now, fields)
            return "failed"
        if outcome in EXCLUDING_OUTCOMES:
            self._exclude(conn, events, job, worker_id, now)
        if failures >= self.config.max_attempts:
            msgs = conn.execute(select(A.c.worker_id, A.c.outcome, A.c.message).where(
                A.c.job_id == job.id, A.c.outcome.in_(FAILURE_OUTCOMES)).order_by(A.c.started_at)).all()
            text = f"{job.name} failed after {failures} attempts: " + "; ".join(
                f"worker {m.worker_id[:8]} {m.outcome}: {m.message}" for m in msgs)
            self._fail_job(conn, events, job.id, job.bake_id, text, now, fields)
            return "failed"
        events.append(("requeued", fields | {"failures": failures}))
        if outcome in EXCLUDING_OUTCOMES and self._fail_stuck(conn, events, now, job.bake_id):
            return conn.execute(select(J.c.state).where(J.c.id == job.id)).scalar()
        return "queued"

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

    def _fail_job(self, conn, events, job_id: int, bake_id: str, text: str, now: float, fields: dict) -> bool:
        """A queued job fails for good, and with it its bake (its other jobs are cancelled)."""
        got = conn.execute(update(J).where(J.c.id == job_id, J.c.state == "queued")
                           .values(state="failed", message=text)).rowcount
        if got != 1:
            return False
        events.append(("failed", fields | {"message": text}))
        bake = conn.execute(select(B).where(B.c.id == bake_id).with_for_update()).first()
        if bake.state in ACTIVE_BAKE_STATES:
            self._cancel_jobs(conn, events, bake_id, now, "another job of the bake failed")
            conn.execute(update(B).where(B.c.id == bake_id).values(state="failed", finished_at=now,
                                                                    message=text))
            events.append(("bake_failed", {"bake_id": bake_id, "message": text}))
        return True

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
                first = conn.execute(select(J.c.id, J.c.name).where(J.c.bake_id == b, J.c.state == "queued")
                                     .order_by(J.c.seq).limit(1)).first()
                if first is not None:
                    candidates[b] = (first.id, first.name, set())
        q = (select(J.c.id, J.c.bake_id, J.c.name, X.c.worker_id).join(X, X.c.job_id == J.c.id)
             .join(B, B.c.id == J.c.bake_id).where(J.c.state == "queued", active).order_by(J.c.seq))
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
                    select(J.c.id).where(J.c.bake_id == B.c.id, J.c.state == "queued").exists()))]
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

    # ------------------------------------------------------------------ assembly
    def bakes_to_assemble(self) -> list[str]:
        with self.engine.connect() as conn:
            return [r.id for r in conn.execute(select(B.c.id).where(B.c.state == "assembling").order_by(B.c.seq))]

    def finish_assembly(self, bake_id: str, result: dict | None, error: str | None = None) -> None:
        now = self.clock()

        def tx(conn, events):
            bake = conn.execute(select(B).where(B.c.id == bake_id).with_for_update()).first()
            if bake is None or bake.state != "assembling":
                return
            if error is None:
                conn.execute(update(B).where(B.c.id == bake_id).values(
                    state="done", finished_at=now, result=json.dumps(result, sort_keys=True)))
                events.append(("bake_done", {"bake_id": bake_id}))
            else:
                conn.execute(update(B).where(B.c.id == bake_id).values(state="failed", finished_at=now,
                                                                        message=f"assembly failed: {error}"))
                events.append(("bake_failed", {"bake_id": bake_id, "message": error}))

        self._tx(tx)

    def defer_assembly(self, bake_id: str, message: str) -> None:
        """Assembly met a condition that passes (a full or read-only disk): the bake stays
        ``assembling`` (its jobs stay done) with ``message`` saying why and when it retries."""

        def tx(conn, events):
            n = conn.execute(update(B).where(B.c.id == bake_id, B.c.state == "assembling")
                             .values(message=message)).rowcount
            if n:
                events.append(("assembly_deferred", {"bake_id": bake_id, "message": message}))

        self._tx(tx)

    def reopen_job(self, bake_id: str, job_name: str, message: str) -> str:
        """Assembly found job ``job_name``'s stored result unusable: the job goes back to the
        queue (a failure counts against max_attempts) and the bake back to ``running``.
        Returns the job's new state."""
        now = self.clock()

        def tx(conn, events):
            bake = conn.execute(select(B).where(B.c.id == bake_id).with_for_update()).first()
            job = conn.execute(select(J.c.id, J.c.failures, J.c.state).where(
                J.c.bake_id == bake_id, J.c.name == job_name)).first()
            if bake is None or job is None or bake.state != "assembling" or job.state != "done":
                return job.state if job is not None else "missing"
            failures = job.failures + 1
            text = f"assembly refused its result: {message}"
            fields = {"job_id": job_name, "bake_id": bake_id, "outcome": "rejected", "message": text}
            if failures >= self.config.max_attempts:
                text = f"{job_name} failed after {failures} attempts: {text}"
                conn.execute(update(J).where(J.c.id == job.id).values(
                    state="failed", failures=failures, message=text, result_sha256=None, result_size=None))
                conn.execute(update(B).where(B.c.id == bake_id).values(state="failed", finished_at=now,
                                                                        message=text))
                events.append(("failed", fields | {"message": text}))
                events.append(("bake_failed", {"bake_id": bake_id, "message": text}))
                return "failed"
            conn.execute(update(J).where(J.c.id == job.id).values(
                state="queued", failures=failures, message=text, result_sha256=None, result_size=None,
                lease_id=None, worker_id=None, lease_expiry=None, progress_done=0, progress_total=0))
            conn.execute(update(B).where(B.c.id == bake_id).values(state="running", message=text))
            events.append(("requeued", fields | {"failures": failures}))
            return "queued"

        return self._tx(tx)

    def done_results(self, key: str) -> dict[str, tuple[str, int]]:
        """``{job name: (result sha256, size)}`` of the done jobs of earlier bakes with this key
        (the same inputs, settings and jobs: the same results, content-addressed)."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(J.c.name, J.c.result_sha256, J.c.result_size).join(B, B.c.id == J.c.bake_id)
                                .where(B.c.key == key, J.c.state == "done", J.c.result_sha256.is_not(None))
                                .order_by(B.c.seq)).all()
        return {r.name: (r.result_sha256, int(r.result_size or 0)) for r in rows}

    def adopt_results(self, bake_id: str, results: dict[str, tuple[str, int]]) -> int:
        """Mark the queued jobs of a new bake named in ``results`` done with those results (a
        resubmit of a bake whose jobs were done); the bake assembles when none is left.
        Returns how many jobs were adopted."""
        now = self.clock()

        def tx(conn, events):
            bake = conn.execute(select(B).where(B.c.id == bake_id).with_for_update()).first()
            if bake is None or bake.state not in ACTIVE_BAKE_STATES:
                return 0
            jobs = conn.execute(select(J.c.id, J.c.name).where(J.c.bake_id == bake_id, J.c.state == "queued")).all()
            n = 0
            for j in jobs:
                if j.name in results:
                    sha, size = results[j.name]
                    n += conn.execute(update(J).where(J.c.id == j.id, J.c.state == "queued").values(
                        state="done", result_sha256=sha, result_size=size, seconds=0.0,
                        message="result reused from an earlier bake of the same inputs")).rowcount
            if n and _one(conn, "unfinished", {"b": bake_id}) is None:
                state = "assembling" if bake.assemble else "done"
                conn.execute(update(B).where(B.c.id == bake_id).values(
                    state=state, started_at=bake.started_at or now,
                    **({"finished_at": now} if state == "done" else {})))
                events.append(("bake_" + state, {"bake_id": bake_id}))
            return n

        return self._tx(tx)

    # ------------------------------------------------------------------ reads
    def bake_row(self, bake_id: str) -> dict:
        with self.engine.connect() as conn:
            row = conn.execute(select(B).where(B.c.id == bake_id)).first()
        if row is None:
            raise NotFound(f"no bake {bake_id}", "bake_id")
        return dict(row._mapping)

    def jobs(self, bake_id: str, *, with_docs: bool = False) -> list[dict]:
        cols = [c for c in J.c if with_docs or c.name != "doc"]
        with self.engine.connect() as conn:
            rows = conn.execute(select(*cols).where(J.c.bake_id == bake_id).order_by(J.c.seq)).all()
        return [dict(r._mapping) for r in rows]

    def attempts(self, bake_id: str) -> list[dict]:
        with self.engine.connect() as conn:
            rows = conn.execute(select(A).where(A.c.bake_id == bake_id).order_by(A.c.started_at)).all()
        return [dict(r._mapping) for r in rows]

    def _progress(self, conn, bake_ids: list[str]) -> dict[str, dict]:
        out: dict[str, dict] = {b: {"queued": 0, "leased": 0, "done": 0, "failed": 0, "cancelled": 0,
                                    "rows_total": 0, "rows_done": 0.0} for b in bake_ids}
        if not bake_ids:
            return out
        rows = conn.execute(select(J.c.bake_id, J.c.state, func.count(), func.sum(J.c.tile_h))
                            .where(J.c.bake_id.in_(bake_ids)).group_by(J.c.bake_id, J.c.state)).all()
        for bid, state, n, rows_h in rows:
            p = out[bid]
            p[state] = int(n)
            p["rows_total"] += int(rows_h or 0)
            if state == "done":
                p["rows_done"] += float(rows_h or 0)
        part = conn.execute(select(J.c.bake_id, J.c.tile_h, J.c.progress_done, J.c.progress_total).where(
            J.c.bake_id.in_(bake_ids), J.c.state == "leased", J.c.progress_total > 0)).all()
        for bid, h, d, t in part:
            out[bid]["rows_done"] += h * min(1.0, d / t)
        return out

    def bake(self, bake_id: str) -> dict:
        with self.engine.connect() as conn:
            row = conn.execute(select(B).where(B.c.id == bake_id)).first()
            if row is None:
                raise NotFound(f"no bake {bake_id}", "bake_id")
            d = dict(row._mapping)
            d["progress"] = self._progress(conn, [bake_id])[bake_id]
        return d

    def list_bakes(self, limit: int = 200, states: Sequence[str] | None = None) -> list[dict]:
        with self.engine.connect() as conn:
            q = select(B).order_by(B.c.seq.desc()).limit(limit)
            if states:
                q = q.where(B.c.state.in_(list(states)))
            rows = [dict(r._mapping) for r in conn.execute(q)]
            prog = self._progress(conn, [r["id"] for r in rows])
        for r in rows:
            r["progress"] = prog[r["id"]]
        return rows

    def worker_state(self, signed_off: bool, last_seen: float, busy: bool, now: float) -> str:
        """signed_off | lost (not seen for more than a lease: its lease would have expired) |
        busy (holds a lease) | online."""
        if signed_off:
            return "signed_off"
        if now - last_seen > self.config.lease_seconds:
            return "lost"
        return "busy" if busy else "online"

    def list_workers(self) -> list[dict]:
        now = self.clock()
        with self.engine.connect() as conn:
            rows = [dict(r._mapping) for r in conn.execute(select(W).order_by(W.c.registered_at))]
            busy = dict(conn.execute(select(J.c.worker_id, J.c.name).where(J.c.state == "leased")).all())
        for r in rows:
            r.pop("token_hash", None)
            r["job_id"] = busy.get(r["id"])
            r["state"] = self.worker_state(r["signed_off"], r["last_seen"], r["job_id"] is not None, now)
            r["online"] = r["state"] in ("online", "busy")
        return rows

    def stats(self) -> dict:
        """Numbers for /metrics: jobs and bakes by state, workers by state."""
        now = self.clock()
        with self.engine.connect() as conn:
            jobs = dict(conn.execute(select(J.c.state, func.count()).group_by(J.c.state)).all())
            bakes = dict(conn.execute(select(B.c.state, func.count()).group_by(B.c.state)).all())
            seen = conn.execute(select(W.c.signed_off, W.c.last_seen, W.c.id.in_(
                select(J.c.worker_id).where(J.c.state == "leased")))).all()
        workers = {"online": 0, "busy": 0, "lost": 0, "signed_off": 0}
        for signed_off, last_seen, busy in seen:
            workers[self.worker_state(bool(signed_off), last_seen, bool(busy), now)] += 1
        return {"jobs": {k: int(v) for k, v in jobs.items()}, "bakes": {k: int(v) for k, v in bakes.items()},
                "workers_online": workers["online"] + workers["busy"], "workers": workers}


class _Deferred(Exception):
    """Raised inside a transaction to commit what was done and then raise ``error``."""

    def __init__(self, error: FarmError):
        super().__init__(str(error))
        self.error = error
