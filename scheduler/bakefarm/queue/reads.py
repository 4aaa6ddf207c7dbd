"""Reads: bakes with their progress, jobs, attempts, and the numbers for /metrics."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import func, select

from ..states import BakeState, JobState, WorkerState
from .base import FarmBase
from .errors import NotFound
from .sql import A, B, J, W

__all__ = ["ReadOps"]

JS = JobState


class ReadOps(FarmBase):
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
        out: dict[str, dict] = {b: {**{s.value: 0 for s in JobState},
                                    "rows_total": 0, "rows_done": 0.0} for b in bake_ids}
        if not bake_ids:
            return out
        rows = conn.execute(select(J.c.bake_id, J.c.state, func.count(), func.sum(J.c.tile_h))
                            .where(J.c.bake_id.in_(bake_ids)).group_by(J.c.bake_id, J.c.state)).all()
        for bid, state, n, rows_h in rows:
            p = out[bid]
            p[JobState(state).value] = int(n)
            p["rows_total"] += int(rows_h or 0)
            if state == JS.DONE:
                p["rows_done"] += float(rows_h or 0)
        part = conn.execute(select(J.c.bake_id, J.c.tile_h, J.c.progress_done, J.c.progress_total).where(
            J.c.bake_id.in_(bake_ids), J.c.state == JS.LEASED, J.c.progress_total > 0)).all()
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
            if states:  # a name that is no bake state matches no bake
                q = q.where(B.c.state.in_([s for s in states if s in BakeState._value2member_map_]))
            rows = [dict(r._mapping) for r in conn.execute(q)]
            prog = self._progress(conn, [r["id"] for r in rows])
        for r in rows:
            r["progress"] = prog[r["id"]]
        return rows

    def stats(self) -> dict:
        """Numbers for /metrics: jobs and bakes by state, workers by state."""
        now = self.clock()
        with self.engine.connect() as conn:
            jobs = dict(conn.execute(select(J.c.state, func.count()).group_by(J.c.state)).all())
            bakes = dict(conn.execute(select(B.c.state, func.count()).group_by(B.c.state)).all())
            seen = conn.execute(select(W.c.signed_off, W.c.last_seen, W.c.id.in_(
                select(J.c.worker_id).where(J.c.state == JS.LEASED)))).all()
        workers = {s.value: 0 for s in WorkerState}
        for signed_off, last_seen, busy in seen:
            workers[self.worker_state(bool(signed_off), last_seen, bool(busy), now)] += 1
        return {"jobs": {str(k): int(v) for k, v in jobs.items()}, "bakes": {str(k): int(v) for k, v in bakes.items()},
                "workers_online": workers[WorkerState.ONLINE] + workers[WorkerState.BUSY], "workers": workers}


