"""bakefarm.queue: the job state machine on a real SQLite file, with a controlled clock."""

from __future__ import annotations

import pytest
from sqlalchemy import inspect

from bakefarm.queue.db import make_engine, migrate
from bakefarm.queue.machine import Conflict, Farm, FarmConfig, Forbidden, Invalid, NotFound
from bakefarm.queue.models import Base


class Clock:
    def __init__(self):
        self.t = 1_000_000.0

    def __call__(self):
        return self.t


def jobs(n, prefix="j"):
    return [{"job_id": f"{prefix}{i}", "product": "ao", "level": 0, "tile": {"x": i, "y": 0, "width": 1, "height": 1}}
            for i in range(n)]


@pytest.fixture
def farm(tmp_path):
    clock = Clock()
    engine = make_engine(tmp_path / "q.db")
    migrate(engine)
    events = []
    f = Farm(engine, FarmConfig(lease_seconds=10, max_attempts=3, blocklist_after=2), clock=clock,
             on_event=lambda k, d: events.append((k, d)))
    f.clock_ = clock
    f.events = events
    yield f
    engine.dispose()


def bake(farm, n=3, source="commit", prefix="j", **kw):
    return farm.create_bake(zone="z", tod=None, product="ao", quality="preview", source=source, jobs=jobs(n, prefix),
                            key=prefix + source, assemble=False, **kw)


def test_migrations_match_the_models(tmp_path):
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    engine = make_engine(tmp_path / "m.db")
    assert migrate(engine) == "0001"
    assert migrate(engine) == "0001"  # idempotent
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []
    with engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
    assert set(inspect(engine).get_table_names()) >= {"workers", "bakes", "jobs", "attempts", "job_exclusions",
                                                      "bake_blocks", "alembic_version"}


def test_lifecycle_and_bake_completion(farm):
    w, token = farm.register_worker("w", "h", "1", 4)
    assert farm.worker_for_token(token) == w and farm.worker_for_token("nope") is None
    b = bake(farm, 2)
    g1 = farm.lease(w)
    assert g1.job["job_id"] == "j0" and farm.bake(b)["state"] == "running"
    assert farm.heartbeat(w, g1.lease_id, 1, 2)[0] == "continue"
    assert farm.complete(w, g1.lease_id, "a" * 64, 10) == ("created", None)
    g2 = farm.lease(w)
    assert farm.complete(w, g2.lease_id, "b" * 64, 10) == ("created", None)  # synthetic: no assembly
    assert farm.bake(b)["state"] == "done"
    assert farm.lease(w) is None
    with pytest.raises(NotFound):
        farm.heartbeat(w, "f" * 32, 0, 0)
    other, _ = farm.register_worker("o", "h", "1", 1)
    with pytest.raises(Forbidden):
        farm.heartbeat(other, g1.lease_id, 0, 0)


def test_artist_bakes_go_first_without_starving_commit_bakes(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    bake(farm, 40, "commit", "c")
    a = bake(farm, 40, "artist", "a")
    order = []
    for _ in range(22):
        g = farm.lease(w)
        order.append("a" if g.bake_id == a else "c")
        farm.complete(w, g.lease_id, "0" * 64, 1)
    assert order[0] == "a"  # the artist's bake goes first
    assert order.count("a") == 20 and order.count("c") == 2  # 10 : 1, and commits still move
    # a new commit bake does not jump ahead on old credit: it joins at the current virtual time
    c2 = bake(farm, 5, "commit", "d")
    got = [farm.lease(w).bake_id for _ in range(12)]
    assert got.count(c2) == 1 and 9 <= got.count(a) <= 11  # neither starved nor ahead of the artist


def test_expired_lease_requeues_excludes_and_blocklists(farm):
    w1, _ = farm.register_worker("w1", "h", "1", 1)
    w2, _ = farm.register_worker("w2", "h", "1", 1)
    bake(farm, 3)
    g = farm.lease(w1)
    farm.clock_.t += 11
    assert farm.expire_leases() == 1
    with pytest.raises(Conflict):
        farm.heartbeat(w1, g.lease_id, 1, 1)
    g2 = farm.lease(w1)
    assert g2.job["job_id"] == "j1"  # excluded from j0
    assert farm.fail(w1, g2.lease_id, "crash") == "queued"
    # two failed jobs of the bake: w1 is kept off the whole bake
    assert farm.lease(w1) is None
    assert any(k == "worker_blocklisted" for k, _ in farm.events)
    assert farm.lease(w2).job["job_id"] == "j0"


def test_heartbeat_past_expiry_is_a_conflict_and_requeues(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    bake(farm, 1)
    g = farm.lease(w)
    farm.clock_.t += 10.5
    with pytest.raises(Conflict):
        farm.heartbeat(w, g.lease_id, 1, 1)
    with pytest.raises(Conflict):
        farm.complete(w, g.lease_id, "a" * 64, 1)
    assert farm.list_bakes()[0]["progress"]["queued"] == 1


def test_fail_after_max_attempts_cancels_the_rest(farm):
    ws = [farm.register_worker(f"w{i}", "h", "1", 1)[0] for i in range(3)]
    b = bake(farm, 3)
    other = farm.lease(ws[2])  # j0, held while j1 fails on the others
    for i, w in enumerate(ws):
        g = farm.lease(w)
        assert g.job["job_id"] == "j1"
        farm.fail(w, g.lease_id, f"boom {i}")
    d = farm.bake(b)
    assert d["state"] == "failed" and "boom 0" in d["message"] and "boom 2" in d["message"]
    assert farm.heartbeat(ws[2], other.lease_id, 1, 1)[0] == "abort"


def test_sign_off_releases_without_counting(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    w2, _ = farm.register_worker("w2", "h", "1", 1)
    bake(farm, 1)
    g = farm.lease(w)
    assert farm.sign_off(w) == 1
    g2 = farm.lease(w2)
    assert g2.job["job_id"] == g.job["job_id"]
    assert farm.jobs(g2.bake_id)[0]["failures"] == 0


def test_bad_bakes_are_refused(farm):
    with pytest.raises(Invalid):
        bake(farm, 0)
    with pytest.raises(Invalid):
        bake(farm, 1, source="robot")
    with pytest.raises(Invalid):
        bake(farm, 1, priority=0)
