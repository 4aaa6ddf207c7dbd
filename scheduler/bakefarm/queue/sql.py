"""The queue's tables, its state constants and its hot-path statements (lease, heartbeat, result).

States in SQL are always bound parameters (``:job_queued``, ``:bake_running``,
``:outcome_done``, bound from :mod:`bakefarm.states`), never literals; the transitions the
prepared statements make are checked against the tables once, here.
"""

from __future__ import annotations

import re
from collections import namedtuple

from ..states import ACTIVE_BAKE_STATES, BAKE_TRANSITIONS, JOB_TRANSITIONS, AttemptOutcome, BakeState, JobState
from .models import Attempt, Bake, BakeBlock, Job, JobExclusion, Worker

__all__ = ["W", "B", "J", "A", "X", "BB", "ACTIVE_BAKE_STATES", "FAILURE_OUTCOMES", "EXCLUDING_OUTCOMES",
           "WAITING_NO_WORKER"]

W = Worker.__table__
B = Bake.__table__
J = Job.__table__
A = Attempt.__table__
X = JobExclusion.__table__
BB = BakeBlock.__table__

# outcomes counted toward max_attempts
FAILURE_OUTCOMES = (AttemptOutcome.FAILED, AttemptOutcome.REJECTED, AttemptOutcome.EXPIRED, AttemptOutcome.BAD_INPUT)
# outcomes that keep the worker off the job (and count toward the bake's blocklist)
EXCLUDING_OUTCOMES = (AttemptOutcome.FAILED, AttemptOutcome.REJECTED)
WAITING_NO_WORKER = "waiting: no worker online"

# every state as a bind parameter: job_<state>, bake_<state>, outcome_<outcome>
_STATE_PARAMS: dict[str, str] = {
    **{f"job_{s.value}": s.value for s in JobState},
    **{f"bake_{s.value}": s.value for s in BakeState},
    **{f"outcome_{s.value}": s.value for s in AttemptOutcome},
}

# Hot paths (lease, heartbeat, result) as prepared text: building and cache-keying Core
# expressions costs more than the queries themselves.
_JOB_COLS = ", ".join(f"j.{c.name}" for c in J.c if c.name != "doc")
# The first CTEs of a PostgreSQL lease, single or batch: whether a lease has expired (then the
# statement takes nothing and the transaction decides), and the first four bakes in fair-share
# order with a job this worker may take.
_LEASE_CANDIDATES_PG = (
    "WITH exp AS (SELECT 1 AS one FROM jobs WHERE state = :job_leased AND lease_expiry < :now LIMIT 1), "
    "cand AS (SELECT b.id, b.priority, b.state, b.submitted_by, b.vpass, b.seq FROM bakes b "
    "WHERE b.state IN (:bake_queued, :bake_running) AND NOT EXISTS (SELECT 1 FROM exp) "
    "AND EXISTS (SELECT 1 FROM jobs j WHERE j.bake_id = b.id AND j.state = :job_queued AND NOT EXISTS "
    "(SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id AND x.worker_id = :w)) "
    "AND NOT EXISTS (SELECT 1 FROM bake_blocks bb WHERE bb.bake_id = b.id AND bb.worker_id = :w) "
    "ORDER BY b.vpass, b.priority DESC, b.seq LIMIT 4), "
)
_Q = {
    "expired_one": ("SELECT id FROM jobs WHERE state = :job_leased AND lease_expiry < :now LIMIT 1"),
    "expired_all": (f"SELECT {_JOB_COLS} FROM jobs j WHERE j.state = :job_leased AND j.lease_expiry < :now"),
    "candidates": (
        "SELECT b.id, b.priority, b.state, b.submitted_by FROM bakes b WHERE b.state IN (:bake_queued, :bake_running) "
        "AND EXISTS (SELECT 1 FROM jobs j WHERE j.bake_id = b.id AND j.state = :job_queued AND NOT EXISTS "
        "(SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id AND x.worker_id = :w)) "
        "AND NOT EXISTS (SELECT 1 FROM bake_blocks bb WHERE bb.bake_id = b.id AND bb.worker_id = :w) "
        "ORDER BY b.vpass, b.priority DESC, b.seq LIMIT 4"),
    "attempt": ("INSERT INTO attempts (lease_id, job_id, bake_id, worker_id, started_at, message) "
                "VALUES (:l, :j, :b, :w, :now, '')"),
    "advance": ("UPDATE bakes SET vpass = vpass + :d WHERE id = :b"),
    "start": ("UPDATE bakes SET vpass = vpass + :d, state = :bake_running, started_at = :now WHERE id = :b"),
    # an artist is one fair-share entity: a lease of any of their bakes advances all their active
    # bakes (created at the artist's vpass: bakes.py), so they sort together against other artists
    "advance_artist": ("UPDATE bakes SET vpass = vpass + :d WHERE submitted_by = :a "
                       "AND state IN (:bake_queued, :bake_running)"),
    "start_only": ("UPDATE bakes SET state = :bake_running, started_at = :now WHERE id = :b"),
    "touch": ("UPDATE workers SET last_seen = :now WHERE id = :w"),
    "lease_row": (f"SELECT a.worker_id AS att_worker_id, a.outcome AS att_outcome, {_JOB_COLS} FROM attempts a "
                  "JOIN jobs j ON j.id = a.job_id WHERE a.lease_id = :l"),
    # a heartbeat of a held, unexpired lease as one statement in autocommit (leases.py)
    "beat": ("UPDATE jobs SET lease_expiry = :e, progress_done = :d, progress_total = :t "
             "WHERE id = (SELECT a.job_id FROM attempts a WHERE a.lease_id = :l AND a.worker_id = :w) "
             "AND lease_id = :l AND state = :job_leased AND lease_expiry >= :now"),
    "extend": ("UPDATE jobs SET lease_expiry = :e, progress_done = :d, progress_total = :t WHERE id = :id"),
    "done": ("UPDATE jobs SET state = :job_done, result_sha256 = :sha, result_size = :size, seconds = :sec, "
             "lease_expiry = NULL, progress_done = :pd, progress_total = :pd WHERE id = :id"),
    "attempt_done": ("UPDATE attempts SET outcome = :outcome_done, ended_at = :now WHERE lease_id = :l"),
    "bake_lock": ("SELECT state, assemble FROM bakes WHERE id = :b"),
    "bake_lock_pg": ("SELECT state, assemble FROM bakes WHERE id = :b FOR UPDATE"),
    # every state but done, as an IN list: `state != done` walks the index over all done jobs of
    # the bake (they sort between cancelled and failed), which made each upload O(done jobs)
    "unfinished": ("SELECT 1 AS one FROM jobs WHERE bake_id = :b AND state IN ("
                   + ", ".join(f":job_{s.value}" for s in JobState if s != JobState.DONE) + ") LIMIT 1"),
    # PostgreSQL: how many of the bake's jobs are not done, up to 33 (leases.py, complete)
    "unfinished_n": ("SELECT count(*) AS n FROM (SELECT 1 FROM jobs WHERE bake_id = :b AND state IN ("
                     + ", ".join(f":job_{s.value}" for s in JobState if s != JobState.DONE) + ") LIMIT 33) t"),
    # PostgreSQL: pick + claim + attempt in one round trip; concurrent leases skip a job
    # another lease has locked (SKIP LOCKED) instead of queueing on its row lock until that
    # transaction commits and then finding the job taken
    "take_pg": (
        "WITH c AS (UPDATE jobs SET state = :job_leased, lease_id = :l, worker_id = :w, lease_expiry = :e, "
        "leased_at = :now, leases = leases + 1, progress_done = 0, progress_total = 0 "
        "WHERE state = :job_queued AND id = (SELECT j.id FROM jobs j WHERE j.bake_id = :b AND j.state = :job_queued "
        "AND NOT EXISTS (SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id AND x.worker_id = :w) "
        "ORDER BY j.seq LIMIT 1 FOR UPDATE SKIP LOCKED) RETURNING id, doc, name), "
        "a AS (INSERT INTO attempts (lease_id, job_id, bake_id, worker_id, started_at, message) "
        "SELECT :l, c.id, :b, :w, :now, '' FROM c) "
        "SELECT c.id, c.doc, c.name FROM c"),
    # SQLite (3.35+): the bake's next job picked and claimed in one statement (UPDATE ... RETURNING)
    "take": (
        "UPDATE jobs SET state = :job_leased, lease_id = :l, worker_id = :w, lease_expiry = :e, leased_at = :now, "
        "leases = leases + 1, progress_done = 0, progress_total = 0 "
        "WHERE state = :job_queued AND id = (SELECT j.id FROM jobs j WHERE j.bake_id = :b AND j.state = :job_queued "
        "AND NOT EXISTS (SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id AND x.worker_id = :w) "
        "ORDER BY j.seq LIMIT 1) RETURNING id, doc, name"),
    # PostgreSQL: done + attempt_done in one round trip
    "done_pg": (
        "WITH d AS (UPDATE jobs SET state = :job_done, result_sha256 = :sha, result_size = :size, seconds = :sec, "
        "lease_expiry = NULL, progress_done = :pd, progress_total = :pd WHERE id = :id RETURNING id) "
        "UPDATE attempts SET outcome = :outcome_done, ended_at = :now WHERE lease_id = :l"),
    # PostgreSQL: a whole lease in one statement, run in autocommit (leases.py): none expired
    # (else one row `expired` and the transaction decides), the first of the four first bakes in
    # fair-share order with a job this worker may take that no concurrent lease holds, claimed
    # with its attempt, the bake's (or the artist's bakes') virtual time advanced, and the
    # worker's last_seen when :touch.  Its row locks last only as long as the statement.
    "lease_pg": (
        _LEASE_CANDIDATES_PG
        + "pick AS (SELECT c.id AS bake_id, c.priority, c.submitted_by, p.id AS job_id FROM cand c "
        "CROSS JOIN LATERAL (SELECT j.id FROM jobs j WHERE j.bake_id = c.id AND j.state = :job_queued "
        "AND NOT EXISTS (SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id AND x.worker_id = :w) "
        "ORDER BY j.seq LIMIT 1 FOR UPDATE SKIP LOCKED) p ORDER BY c.vpass, c.priority DESC, c.seq LIMIT 1), "
        "c AS (UPDATE jobs SET state = :job_leased, lease_id = :l, worker_id = :w, lease_expiry = :e, "
        "leased_at = :now, leases = leases + 1, progress_done = 0, progress_total = 0 FROM pick "
        "WHERE jobs.id = pick.job_id AND jobs.state = :job_queued "
        "RETURNING jobs.id, jobs.doc, jobs.name, pick.bake_id, pick.priority, pick.submitted_by), "
        "a AS (INSERT INTO attempts (lease_id, job_id, bake_id, worker_id, started_at, message) "
        "SELECT :l, c.id, c.bake_id, :w, :now, '' FROM c), "
        "adv AS (UPDATE bakes SET vpass = bakes.vpass + CAST(1 AS DOUBLE PRECISION) / c.priority, "
        "state = CASE WHEN bakes.id = c.bake_id THEN :bake_running ELSE bakes.state END, "
        "started_at = CASE WHEN bakes.id = c.bake_id AND bakes.state = :bake_queued THEN :now "
        "ELSE bakes.started_at END FROM c WHERE bakes.id = c.bake_id OR (c.submitted_by IS NOT NULL "
        "AND bakes.submitted_by = c.submitted_by AND bakes.state IN (:bake_queued, :bake_running))), "
        "t AS (UPDATE workers SET last_seen = :now WHERE id = :w AND CAST(:touch AS BOOLEAN)) "
        "SELECT c.id, c.doc, c.name, c.bake_id, false AS expired FROM c "
        "UNION ALL SELECT NULL, NULL, NULL, NULL, true FROM exp"),
    # PostgreSQL: a held, unexpired lease's result recorded in one statement, run in autocommit
    # (leases.py): the job done, its attempt done, the worker's last_seen when :touch, and how
    # many other jobs of the bake are unfinished (up to 33); got = 0: the lease is not held
    # (the transaction decides)
    "done_one_pg": (
        "WITH d AS (UPDATE jobs SET state = :job_done, result_sha256 = :sha, result_size = :size, seconds = :sec, "
        "lease_expiry = NULL, progress_done = :pd, progress_total = :pd "
        "WHERE id = :id AND lease_id = :l AND state = :job_leased AND lease_expiry >= :now RETURNING id), "
        "a AS (UPDATE attempts SET outcome = :outcome_done, ended_at = :now "
        "WHERE lease_id = :l AND EXISTS (SELECT 1 FROM d)), "
        "t AS (UPDATE workers SET last_seen = :now WHERE id = :w AND CAST(:touch AS BOOLEAN) "
        "AND EXISTS (SELECT 1 FROM d)) "
        "SELECT (SELECT count(*) FROM d) AS got, (SELECT count(*) FROM (SELECT 1 FROM jobs "
        "WHERE bake_id = :b AND id <> :id AND state IN ("
        + ", ".join(f":job_{s.value}" for s in JobState if s != JobState.DONE) + ") LIMIT 33) x) AS n"),
    # Batch leases (batches.py): up to :n jobs of one bake claimed in one statement, each with its
    # own lease id (random, made by the database: 16 random bytes as 32 hex digits, as _new_id)
    "take_many": (
        "UPDATE jobs SET state = :job_leased, lease_id = lower(hex(randomblob(16))), worker_id = :w, "
        "lease_expiry = :e, leased_at = :now, leases = leases + 1, progress_done = 0, progress_total = 0 "
        "WHERE state = :job_queued AND id IN (SELECT j.id FROM jobs j WHERE j.bake_id = :b "
        "AND j.state = :job_queued AND NOT EXISTS (SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id "
        "AND x.worker_id = :w) ORDER BY j.seq LIMIT :n) RETURNING id, doc, name, seq, lease_id"),
    "take_many_pg": (
        "WITH c AS (UPDATE jobs SET state = :job_leased, lease_id = replace(CAST(gen_random_uuid() AS TEXT), '-', ''), "
        "worker_id = :w, lease_expiry = :e, leased_at = :now, leases = leases + 1, progress_done = 0, "
        "progress_total = 0 WHERE state = :job_queued AND id IN (SELECT j.id FROM jobs j WHERE j.bake_id = :b "
        "AND j.state = :job_queued AND NOT EXISTS (SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id "
        "AND x.worker_id = :w) ORDER BY j.seq LIMIT :n FOR UPDATE SKIP LOCKED) "
        "RETURNING id, doc, name, seq, lease_id), "
        "a AS (INSERT INTO attempts (lease_id, job_id, bake_id, worker_id, started_at, message) "
        "SELECT c.lease_id, c.id, :b, :w, :now, '' FROM c) "
        "SELECT c.id, c.doc, c.name, c.seq, c.lease_id FROM c"),
    # PostgreSQL: a batch lease as one statement in autocommit, as lease_pg: up to :n jobs of the
    # first bake in fair-share order that has jobs this worker may take and no concurrent lease
    # holds (SKIP LOCKED) -- at most the bake's queued jobs over the workers online, at least one
    # -- claimed with their attempts, the bake's (or the artist's bakes') virtual
    # time advanced by one stride per job, the worker's last_seen when :touch
    "lease_many_pg": (
        _LEASE_CANDIDATES_PG
        + "pick AS (SELECT c.id AS bake_id, c.priority, c.submitted_by, c.vpass, c.seq AS bseq, p.id AS job_id, "
        "p.seq AS jseq FROM cand c CROSS JOIN LATERAL (SELECT j.id, j.seq FROM jobs j WHERE j.bake_id = c.id "
        "AND j.state = :job_queued AND NOT EXISTS (SELECT 1 FROM job_exclusions x WHERE x.job_id = j.id "
        "AND x.worker_id = :w) ORDER BY j.seq LIMIT :n FOR UPDATE SKIP LOCKED) p), "
        "first AS (SELECT bake_id, priority, submitted_by FROM pick ORDER BY vpass, priority DESC, bseq LIMIT 1), "
        "share AS (SELECT least(:n, greatest(1, (SELECT count(*) FROM (SELECT 1 FROM jobs WHERE bake_id = "
        "(SELECT bake_id FROM first) AND state = :job_queued LIMIT :cap) q) / (SELECT greatest(1, count(*)) "
        "FROM workers WHERE NOT signed_off AND last_seen >= :since))) AS k), "
        "take AS (SELECT pick.job_id FROM pick JOIN first ON pick.bake_id = first.bake_id "
        "ORDER BY pick.jseq LIMIT (SELECT k FROM share)), "
        # joined on the primary key (an IN (subquery) here was a nested loop over every queued job)
        "c AS (UPDATE jobs SET state = :job_leased, lease_id = replace(CAST(gen_random_uuid() AS TEXT), '-', ''), "
        "worker_id = :w, lease_expiry = :e, leased_at = :now, leases = leases + 1, progress_done = 0, "
        "progress_total = 0 FROM take, first WHERE jobs.id = take.job_id AND jobs.state = :job_queued "
        "RETURNING jobs.id, jobs.doc, jobs.name, jobs.seq, jobs.lease_id, first.bake_id, first.priority, "
        "first.submitted_by), "
        "a AS (INSERT INTO attempts (lease_id, job_id, bake_id, worker_id, started_at, message) "
        "SELECT c.lease_id, c.id, c.bake_id, :w, :now, '' FROM c), "
        "k AS (SELECT bake_id, priority, submitted_by, count(*) AS k FROM c GROUP BY bake_id, priority, submitted_by), "
        "adv AS (UPDATE bakes SET vpass = bakes.vpass + CAST(k.k AS DOUBLE PRECISION) / k.priority, "
        "state = CASE WHEN bakes.id = k.bake_id THEN :bake_running ELSE bakes.state END, "
        "started_at = CASE WHEN bakes.id = k.bake_id AND bakes.state = :bake_queued THEN :now "
        "ELSE bakes.started_at END FROM k WHERE bakes.id = k.bake_id OR (k.submitted_by IS NOT NULL "
        "AND bakes.submitted_by = k.submitted_by AND bakes.state IN (:bake_queued, :bake_running))), "
        "t AS (UPDATE workers SET last_seen = :now WHERE id = :w AND CAST(:touch AS BOOLEAN)) "
        "SELECT c.id, c.doc, c.name, c.seq, c.lease_id, c.bake_id, false AS expired FROM c "
        "UNION ALL SELECT NULL, NULL, NULL, NULL, NULL, NULL, true FROM exp"),
    # a batch's fair part of its bake (batches.py): the bake's queued jobs (counted up to :cap)
    # and the workers online to share them
    "batch_share": (
        "SELECT (SELECT count(*) FROM (SELECT 1 FROM jobs WHERE bake_id = :b AND state = :job_queued "
        "LIMIT :cap) q) AS queued, (SELECT count(*) FROM workers WHERE NOT signed_off "
        "AND last_seen >= :since) AS online"),
    # the batch heartbeat's common case (batches.py): every listed lease the worker holds,
    # unexpired, extended in one statement; :items is a JSON list of {l, d, t}; the lease ids
    # it extended come back (the others: the per-lease transaction decides)
    "beat_many": (
        "UPDATE jobs SET lease_expiry = :e, progress_done = v.d, progress_total = v.t "
        "FROM (SELECT json_extract(value, '$.l') AS l, json_extract(value, '$.d') AS d, "
        "json_extract(value, '$.t') AS t FROM json_each(:items)) v "
        "WHERE jobs.lease_id = v.l AND jobs.worker_id = :w AND jobs.state = :job_leased "
        "AND jobs.lease_expiry >= :now RETURNING jobs.lease_id"),
    "beat_many_pg": (
        "UPDATE jobs SET lease_expiry = :e, progress_done = v.d, progress_total = v.t "
        "FROM jsonb_to_recordset(CAST(:items AS JSONB)) AS v(l TEXT, d INTEGER, t INTEGER) "
        "WHERE jobs.lease_id = v.l AND jobs.worker_id = :w AND jobs.state = :job_leased "
        "AND jobs.lease_expiry >= :now RETURNING jobs.lease_id"),
    # active bakes whose every job is done (a completion a crash interrupted: leases.py)
    "complete_bakes": (
        "SELECT b.id FROM bakes b WHERE b.state IN (:bake_queued, :bake_running) "
        "AND EXISTS (SELECT 1 FROM jobs j WHERE j.bake_id = b.id AND j.state = :job_done) "
        "AND NOT EXISTS (SELECT 1 FROM jobs j WHERE j.bake_id = b.id AND j.state IN ("
        + ", ".join(f":job_{s.value}" for s in JobState if s != JobState.DONE) + "))"),
}
# the transitions the statements above make: take, done (of a held lease), start
JOB_TRANSITIONS.check(JobState.QUEUED, JobState.LEASED)
JOB_TRANSITIONS.check(JobState.LEASED, JobState.DONE)
BAKE_TRANSITIONS.check(BakeState.QUEUED, BakeState.RUNNING)
if ACTIVE_BAKE_STATES != (BakeState.QUEUED, BakeState.RUNNING):  # pragma: no cover - the IN lists
    raise RuntimeError("sql.py: the candidates and advance_artist statements list the active bake states")

_PG_PARAM = re.compile(r"(?<![:\w]):(\w+)")
_ROW_TYPES: dict[tuple, type] = {}
# the state parameters each statement uses
_BOUND: dict[str, dict[str, str]] = {
    name: {k: v for k, v in _STATE_PARAMS.items() if re.search(rf":{k}\b", q)} for name, q in _Q.items()}
_TEXT: dict[tuple[str, bool], str] = {}


def _sql(conn, name: str) -> str:
    pg = conn.dialect.name == "postgresql"
    text = _TEXT.get((name, pg))
    if text is None:
        q = _Q[name]
        text = _TEXT[(name, pg)] = _PG_PARAM.sub(r"%(\1)s", q) if pg else q
    return text


def _cursor(conn, name: str, params: dict):
    """Run a hot-path statement on the transaction's DBAPI connection (no SQLAlchemy
    statement machinery: that costs more than the query itself)."""
    bound = _BOUND[name]
    cur = conn.connection.dbapi_connection.cursor()
    cur.execute(_sql(conn, name), {**bound, **params} if bound else params)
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

