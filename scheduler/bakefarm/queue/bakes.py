"""Bakes: create (with dedupe by key and reuse of earlier results; an artist's new bake
supersedes their own stale one), cancel (an artist only their own), supersede, fail, and the
assembly steps (assembling -> done | failed, a refused result reopens its job)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence

from sqlalchemy import Float, case, cast, func, insert, select, update

from ..states import (
    ACTIVE_BAKE_STATES,
    BAKE_TRANSITIONS,
    FINAL_BAKE_STATES,
    JOB_TRANSITIONS,
    AttemptOutcome,
    BakeState,
    JobState,
)
from .base import FarmBase, _new_id
from .errors import Conflict, Forbidden, Invalid, NotFound
from .sql import A, B, J, _one

__all__ = ["BakeOps", "job_doc_hash"]

BS, JS = BakeState, JobState


def job_doc_hash(doc_json: str) -> str:
    """The identity of a job's work: its stored document (canonical JSON).  Equal documents
    bake equal bytes (the inputs are content-addressed and the baker is deterministic)."""
    return hashlib.sha256(doc_json.encode("utf-8")).hexdigest()


_CANCELLABLE_JOBS = JOB_TRANSITIONS.sources(JS.CANCELLED)  # queued, leased


def _same_files(a_json: str, b_json: str) -> bool:
    """Two bakes' stored input lists name the same files (in any order)."""
    def key(text: str) -> list[tuple[str, str]]:
        return sorted((f["path"], f["sha256"]) for f in json.loads(text or "[]"))

    return key(a_json) == key(b_json)


class BakeOps(FarmBase):
    def find_bake(self, key: str) -> dict | None:
        """The newest bake with this key that is not failed or cancelled (dedupe)."""
        with self.engine.connect() as conn:
            row = conn.execute(select(B).where(B.c.key == key, B.c.state.not_in((BS.FAILED, BS.CANCELLED)))
                               .order_by(B.c.seq.desc()).limit(1)).first()
        return dict(row._mapping) if row else None

    def create_bake(self, *, zone: str, tod: str | None, product: str, quality: str,
                    source: str, jobs: Sequence[dict], key: str, source_ref: str = "",
                    priority: int | None = None, samples: int | None = None,
                    inputs: Iterable[dict] = (), assemble: bool = True, submitted_by: str | None = None,
                    region: Sequence[float] | None = None, base_commit: str | None = None) -> str:
        """Queue a bake and its jobs (protocol job documents, in order); returns its id.
        ``submitted_by``: the artist token's name (None: a commit or the shared submit token);
        ``region`` (x0, z0, x1, z1 metres, stored as JSON) and ``base_commit``: a region bake."""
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
        region_json = None if region is None else json.dumps([float(c) for c in region])
        job_state = JOB_TRANSITIONS.check(None, JS.QUEUED)

        def tx(conn, events):
            seq = (conn.execute(select(func.max(B.c.seq))).scalar() or 0) + 1
            vstart = self._start_vpass(conn, submitted_by, source, source_ref)
            conn.execute(insert(B).values(
                id=bake_id, seq=seq, key=key, zone=zone, tod=tod, product=product, quality=quality,
                samples=samples, source=source, source_ref=source_ref, priority=priority,
                vpass=vstart, state=BAKE_TRANSITIONS.check(None, BS.QUEUED), inputs=inputs_json,
                job_count=len(jobs),
                created_at=now, message="", assemble=assemble, submitted_by=submitted_by,
                region=region_json, base_commit=base_commit))
            conn.execute(insert(J), [{
                "bake_id": bake_id, "seq": i, "name": str(doc["job_id"]), "product": str(doc["product"]),
                "level": int(doc["level"]), "tile_w": int(doc["tile"]["width"]),
                "tile_h": int(doc["tile"]["height"]), "doc": json.dumps(doc, sort_keys=True),
                "state": job_state, "leases": 0, "failures": 0, "progress_done": 0, "progress_total": 0,
                "message": "",
            } for i, doc in enumerate(jobs)])
            events.append(("bake_created", {"bake_id": bake_id, "zone": zone, "tod": tod,
                                            "product": product, "source": source, "priority": priority,
                                            "jobs": len(jobs), "submitted_by": submitted_by}))
            if submitted_by is not None:
                self._supersede_own(conn, events, bake_id, submitted_by, now)

        self._tx(tx)
        return bake_id

    def _start_vpass(self, conn, submitted_by: str | None, source: str = "", source_ref: str = "") -> float:
        """Where a new bake starts in virtual time.  An artist's bakes share one virtual time
        (the artist is the fair-share entity: leases.py advances all of them together), so a
        new bake of an artist with active bakes joins them there.  A commit's bakes (the same
        ``source_ref``) run one after another: a new one starts where the commit's active bakes
        end (their vpass plus their queued jobs over their priority).  The commit is checked in
        when its last bake is assembled, so baking them side by side would only make them all end
        together, each assembly then waiting for the others; one after another, the earlier
        bakes' assembly and push ahead run while the later ones bake.  Any other bake starts at
        the smallest vpass of the active bakes (no old credit, no waiting for a backlog)."""
        if submitted_by is not None:
            own = conn.execute(select(func.max(B.c.vpass)).where(
                B.c.submitted_by == submitted_by, B.c.state.in_(ACTIVE_BAKE_STATES))).scalar()
            if own is not None:
                return float(own)
        vmin = float(conn.execute(select(func.min(B.c.vpass)).where(B.c.state.in_(ACTIVE_BAKE_STATES))).scalar()
                     or 0.0)
        if submitted_by is None and source == "commit" and source_ref:
            queued = (select(func.count()).where(J.c.bake_id == B.c.id, J.c.state == JS.QUEUED)
                      .correlate(B).scalar_subquery())
            end = conn.execute(select(func.max(B.c.vpass + cast(queued, Float) / B.c.priority)).where(
                B.c.source == "commit", B.c.source_ref == source_ref, B.c.submitted_by.is_(None),
                B.c.state.in_(ACTIVE_BAKE_STATES))).scalar()
            if end is not None:
                return max(vmin, float(end))
        return vmin

    def _supersede_own(self, conn, events, bake_id: str, artist: str, now: float) -> None:
        """An artist's new bake of a (zone, time of day, product) supersedes their own older
        unfinished bakes of it whose inputs, region or base commit differ (a re-submit after an
        edit: the old result is stale).  The same inputs at another quality or sample count are
        kept: a preview-quality bake and its final-quality successor run side by side.  Other
        artists' bakes are never touched."""
        new = conn.execute(select(B).where(B.c.id == bake_id)).first()
        older = conn.execute(select(B).where(
            B.c.submitted_by == artist, B.c.zone == new.zone, B.c.product == new.product, B.c.id != bake_id,
            B.c.state.in_(ACTIVE_BAKE_STATES)).order_by(B.c.seq)).all()
        for old in older:
            if old.tod != new.tod:
                continue
            if (_same_files(old.inputs, new.inputs) and old.region == new.region
                    and old.base_commit == new.base_commit):
                continue
            self._supersede(conn, events, old.id, f"superseded by {artist}'s newer bake {bake_id[:8]} "
                                                  "(other inputs or region)", now)

    def cancel_bake(self, bake_id: str, *, artist: str | None = None) -> dict:
        """Cancel a bake and its queued and leased jobs.  ``artist``: the caller is that
        artist's token, which may cancel only the bakes it submitted (Forbidden otherwise)."""
        now = self.clock()

        def tx(conn, events):
            bake = conn.execute(select(B).where(B.c.id == bake_id)).first()
            if bake is None:
                raise NotFound(f"no bake {bake_id}", "bake_id")
            if artist is not None and bake.submitted_by != artist:
                by = (f"artist {bake.submitted_by}" if bake.submitted_by is not None
                      else f"a commit ({bake.source_ref[:12] or 'the repository watcher'})" if bake.source == "commit"
                      else "the shared submit token")
                raise Forbidden(f"bake {bake_id} was submitted by {by}: artist {artist}'s token may cancel only "
                                "the bakes it submitted", "bake_id")
            if bake.state in FINAL_BAKE_STATES:
                raise Conflict(f"bake {bake_id} is already {bake.state}", "bake_id")
            state = BAKE_TRANSITIONS.check(bake.state, BS.CANCELLED)
            self._cancel_jobs(conn, events, bake_id, now, "bake cancelled")
            conn.execute(update(B).where(B.c.id == bake_id).values(state=state, finished_at=now,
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
            self._supersede(conn, events, bake_id, message, now)

        self._tx(tx)
        return self.bake(bake_id)

    def _supersede(self, conn, events, bake_id: str, message: str, now: float) -> None:
        bake = conn.execute(select(B).where(B.c.id == bake_id).with_for_update()).first()
        if bake is None:
            raise NotFound(f"no bake {bake_id}", "bake_id")
        if bake.state not in ACTIVE_BAKE_STATES:
            return
        n = conn.execute(update(J).where(J.c.bake_id == bake_id, J.c.state == JS.QUEUED)
                         .values(state=JOB_TRANSITIONS.check(JS.QUEUED, JS.CANCELLED))).rowcount
        if n == 0:
            conn.execute(update(B).where(B.c.id == bake_id).values(
                message=f"{message} (finishing: kept as cache)"))
            return
        conn.execute(update(B).where(B.c.id == bake_id).values(
            state=BAKE_TRANSITIONS.check(bake.state, BS.CANCELLED), finished_at=now, message=message))
        events.append(("bake_cancelled", {"bake_id": bake_id, "detail": message}))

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
                samples=None, source=source, source_ref=source_ref, priority=1, vpass=0.0,
                state=BAKE_TRANSITIONS.check(None, BS.FAILED),
                inputs="[]", job_count=0, created_at=now, finished_at=now, message=message, assemble=False))
            events.append(("bake_failed", {"bake_id": bake_id, "zone": zone, "tod": tod, "product": product,
                                           "source": source, "message": message}))

        self._tx(tx)
        return bake_id

    def _cancel_jobs(self, conn, events, bake_id: str, now: float, why: str) -> None:
        leased = conn.execute(select(J.c.id, J.c.lease_id, J.c.worker_id).where(
            J.c.bake_id == bake_id, J.c.state == JS.LEASED)).all()
        for j in leased:
            conn.execute(update(A).where(A.c.lease_id == j.lease_id, A.c.outcome.is_(None))
                         .values(outcome=AttemptOutcome.CANCELLED, ended_at=now, message=why))
        # leased jobs keep lease_id/worker_id so that a heartbeat answers "abort"
        conn.execute(update(J).where(J.c.bake_id == bake_id, J.c.state.in_(_CANCELLABLE_JOBS))
                     .values(state=JS.CANCELLED, lease_expiry=None))

    def _fail_job(self, conn, events, job_id: int, bake_id: str, text: str, now: float, fields: dict) -> bool:
        """A queued job fails for good, and with it its bake (its other jobs are cancelled)."""
        got = conn.execute(update(J).where(J.c.id == job_id, J.c.state == JS.QUEUED)
                           .values(state=JOB_TRANSITIONS.check(JS.QUEUED, JS.FAILED), message=text)).rowcount
        if got != 1:
            return False
        events.append(("failed", fields | {"message": text}))
        bake = conn.execute(select(B).where(B.c.id == bake_id).with_for_update()).first()
        if bake.state in ACTIVE_BAKE_STATES:
            state = BAKE_TRANSITIONS.check(bake.state, BS.FAILED)
            self._cancel_jobs(conn, events, bake_id, now, "another job of the bake failed")
            conn.execute(update(B).where(B.c.id == bake_id).values(state=state, finished_at=now, message=text))
            events.append(("bake_failed", {"bake_id": bake_id, "message": text}))
        return True

    # ------------------------------------------------------------------ assembly
    def bakes_to_assemble(self) -> list[str]:
        """The bakes whose jobs are all done, artist bakes first (they go ahead of commit bakes
        in assembly as in the queue; they are small), then in creation order."""
        commit_last = case((B.c.source == "commit", 1), else_=0)
        with self.engine.connect() as conn:
            return [r.id for r in conn.execute(select(B.c.id).where(B.c.state == BS.ASSEMBLING)
                                               .order_by(commit_last, B.c.seq))]

    def finish_assembly(self, bake_id: str, result: dict | None, error: str | None = None) -> None:
        now = self.clock()

        def tx(conn, events):
            bake = conn.execute(select(B).where(B.c.id == bake_id).with_for_update()).first()
            if bake is None or bake.state != BS.ASSEMBLING:
                return
            if error is None:
                conn.execute(update(B).where(B.c.id == bake_id).values(
                    state=BAKE_TRANSITIONS.check(bake.state, BS.DONE), finished_at=now,
                    result=json.dumps(result, sort_keys=True)))
                events.append(("bake_done", {"bake_id": bake_id}))
            else:
                conn.execute(update(B).where(B.c.id == bake_id).values(
                    state=BAKE_TRANSITIONS.check(bake.state, BS.FAILED), finished_at=now,
                    message=f"assembly failed: {error}"))
                events.append(("bake_failed", {"bake_id": bake_id, "message": error}))

        self._tx(tx)

    def defer_assembly(self, bake_id: str, message: str) -> None:
        """Assembly met a condition that passes (a full or read-only disk): the bake stays
        ``assembling`` (its jobs stay done) with ``message`` saying why and when it retries."""

        def tx(conn, events):
            n = conn.execute(update(B).where(B.c.id == bake_id, B.c.state == BS.ASSEMBLING)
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
            if bake is None or job is None or bake.state != BS.ASSEMBLING or job.state != JS.DONE:
                return job.state if job is not None else "missing"
            failures = job.failures + 1
            text = f"assembly refused its result: {message}"
            fields = {"job_id": job_name, "bake_id": bake_id, "outcome": AttemptOutcome.REJECTED, "message": text}
            if failures >= self.config.max_attempts:
                text = f"{job_name} failed after {failures} attempts: {text}"
                conn.execute(update(J).where(J.c.id == job.id).values(
                    state=JOB_TRANSITIONS.check(job.state, JS.FAILED), failures=failures, message=text,
                    result_sha256=None, result_size=None))
                conn.execute(update(B).where(B.c.id == bake_id).values(
                    state=BAKE_TRANSITIONS.check(bake.state, BS.FAILED), finished_at=now, message=text))
                events.append(("failed", fields | {"message": text}))
                events.append(("bake_failed", {"bake_id": bake_id, "message": text}))
                return JS.FAILED
            conn.execute(update(J).where(J.c.id == job.id).values(
                state=JOB_TRANSITIONS.check(job.state, JS.QUEUED), failures=failures, message=text, result_sha256=None,
                result_size=None,
                lease_id=None, worker_id=None, lease_expiry=None, progress_done=0, progress_total=0))
            conn.execute(update(B).where(B.c.id == bake_id).values(
                state=BAKE_TRANSITIONS.check(bake.state, BS.RUNNING), message=text))
            events.append(("requeued", fields | {"failures": failures}))
            return JS.QUEUED

        return self._tx(tx)

    def done_results(self, key: str) -> dict[str, tuple[str, int]]:
        """``{job document hash: (result sha256, size)}`` of the done jobs of earlier bakes with
        this key (:func:`job_doc_hash`: the same job document bakes the same bytes)."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(J.c.doc, J.c.result_sha256, J.c.result_size).join(B, B.c.id == J.c.bake_id)
                                .where(B.c.key == key, J.c.state == JS.DONE, J.c.result_sha256.is_not(None))
                                .order_by(B.c.seq)).all()
        return {job_doc_hash(r.doc): (r.result_sha256, int(r.result_size or 0)) for r in rows}

    def adopt_results(self, bake_id: str, results: dict[str, tuple[str, int]]) -> int:
        """Mark the queued jobs of a new bake whose document hash is in ``results`` (from
        :meth:`done_results`) done with those results (a resubmit of a bake whose jobs were
        done); the bake assembles when none is left.  Returns how many jobs were adopted."""
        now = self.clock()

        def tx(conn, events):
            bake = conn.execute(select(B).where(B.c.id == bake_id).with_for_update()).first()
            if bake is None or bake.state not in ACTIVE_BAKE_STATES:
                return 0
            jobs = conn.execute(select(J.c.id, J.c.doc).where(J.c.bake_id == bake_id, J.c.state == JS.QUEUED)).all()
            n = 0
            for j in jobs:
                earlier = results.get(job_doc_hash(j.doc))
                if earlier is not None:
                    sha, size = earlier
                    n += conn.execute(update(J).where(J.c.id == j.id, J.c.state == JS.QUEUED).values(
                        state=JOB_TRANSITIONS.check(JS.QUEUED, JS.DONE), result_sha256=sha, result_size=size,
                        seconds=0.0, message="result reused from an earlier bake of the same inputs")).rowcount
            if n and _one(conn, "unfinished", {"b": bake_id}) is None:
                state = BAKE_TRANSITIONS.check(bake.state, BS.ASSEMBLING if bake.assemble else BS.DONE)
                conn.execute(update(B).where(B.c.id == bake_id).values(
                    state=state, started_at=bake.started_at or now,
                    **({"finished_at": now} if state == BS.DONE else {})))
                events.append(("bake_" + state, {"bake_id": bake_id}))
            return n

        return self._tx(tx)
