"""bakefarm.queue: the job state machine on a real SQLite file and a real PostgreSQL, with a
controlled clock."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from sqlalchemy import inspect, select

from bakefarm.queue.db import make_engine, migrate
from bakefarm.queue.machine import WAITING_NO_WORKER, Conflict, Farm, FarmConfig, Forbidden, Invalid, NotFound
from bakefarm.queue.models import BakeBlock, Base, JobExclusion

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "farm"))
from farmkit import postgres  # noqa: E402,F401  (the PostgreSQL cluster fixture)


class Clock:
    def __init__(self):
        self.t = 1_000_000.0

    def __call__(self):
        return self.t


def jobs(n, prefix="j"):
    return [{"job_id": f"{prefix}{i}", "product": "ao", "level": 0, "tile": {"x": i, "y": 0, "width": 1, "height": 1}}
            for i in range(n)]


@pytest.fixture(params=["sqlite", "postgresql"])
def engine(request, tmp_path):
    url = tmp_path / "q.db" if request.param == "sqlite" else request.getfixturevalue("postgres").new_database()
    engine = make_engine(url)
    migrate(engine)
    yield engine
    engine.dispose()


def make_farm(engine, clock, **cfg):
    events = []
    f = Farm(engine, FarmConfig(**{"lease_seconds": 10, "max_attempts": 3, "blocklist_after": 2, **cfg}),
             clock=clock, on_event=lambda k, d: events.append((k, d)))
    f.clock_ = clock
    f.events = events
    return f


@pytest.fixture
def farm(engine):
    return make_farm(engine, Clock())


def bake(farm, n=3, source="commit", prefix="j", **kw):
    return farm.create_bake(zone="z", tod=None, product="ao", quality="preview", source=source, jobs=jobs(n, prefix),
                            key=prefix + source, assemble=False, **kw)


def test_migrations_match_the_models(tmp_path):
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    engine = make_engine(tmp_path / "m.db")
    assert migrate(engine) == "0002"
    assert migrate(engine) == "0002"  # idempotent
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


def exclusions(farm):
    with farm.engine.connect() as conn:
        return (conn.execute(select(JobExclusion.__table__)).all(), conn.execute(select(BakeBlock.__table__)).all())


def test_failures_exclude_and_blocklist(farm):
    w1, _ = farm.register_worker("w1", "h", "1", 1)
    w2, _ = farm.register_worker("w2", "h", "1", 1)
    b = bake(farm, 3)
    g = farm.lease(w1)
    assert farm.fail(w1, g.lease_id, "crash 1") == "queued"  # w2 may still take it
    g2 = farm.lease(w1)
    assert g2.job["job_id"] == "j1"  # excluded from j0
    assert farm.fail(w1, g2.lease_id, "crash 2") == "queued"
    # two failed jobs of the bake: w1 is kept off the whole bake
    assert farm.lease(w1) is None
    assert any(k == "worker_blocklisted" for k, _ in farm.events)
    # the workers list says so (the dashboard's blocklist column): the bake, and the jobs still to bake
    shown = {w["name"]: w for w in farm.list_workers()}
    assert shown["w1"]["blocklisted_bakes"] == [b] and shown["w1"]["excluded_jobs"] == ["j0", "j1"]
    assert shown["w2"]["blocklisted_bakes"] == [] and shown["w2"]["excluded_jobs"] == []
    assert farm.lease(w2).job["job_id"] == "j0"


def test_an_expired_lease_counts_but_does_not_exclude(farm):
    """Row 2: one worker stopped past its lease gets the job again (the old rule excluded it:
    the bake hung in running); expiries still count toward max_attempts."""
    w, _ = farm.register_worker("w", "h", "1", 1)
    b = bake(farm, 2)
    for attempt in (1, 2):
        g = farm.lease(w)
        assert g.job["job_id"] == "j0"
        farm.clock_.t += 11
        assert farm.expire_leases() == 1
        with pytest.raises(Conflict):
            farm.heartbeat(w, g.lease_id, 1, 1)
        assert farm.jobs(b)[0]["failures"] == attempt
    assert exclusions(farm) == ([], [])
    assert farm.fail_unrunnable() == 0 and farm.bake(b)["state"] == "running"
    g = farm.lease(w)
    assert g.job["job_id"] == "j0"  # still the same worker: nothing holds the expiries against it
    farm.clock_.t += 11
    farm.expire_leases()
    d = farm.bake(b)
    assert d["state"] == "failed" and "j0 failed after 3 attempts" in d["message"], d["message"]
    assert d["message"].count("expired: lease expired") == 3


def test_heartbeat_past_expiry_is_a_conflict_and_a_late_upload_is_recorded(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    b = bake(farm, 1)
    g = farm.lease(w)
    farm.clock_.t += 10.5
    with pytest.raises(Conflict):
        farm.heartbeat(w, g.lease_id, 1, 1)
    assert farm.list_bakes()[0]["progress"]["queued"] == 1
    # the job is still queued (nobody leased it again): the late result is a valid result
    assert farm.complete(w, g.lease_id, "a" * 64, 1) == ("created", None)
    (job,) = farm.jobs(b)
    assert (job["state"], job["failures"], job["result_sha256"]) == ("done", 0, "a" * 64)
    assert [a["outcome"] for a in farm.attempts(b)] == ["done"]
    assert farm.bake(b)["state"] == "done"
    assert farm.complete(w, g.lease_id, "a" * 64, 1) == ("identical", None)  # done once
    with pytest.raises(Conflict):
        farm.complete(w, g.lease_id, "b" * 64, 1)


def test_a_late_upload_after_the_job_was_leased_again_is_refused(farm):
    w1, _ = farm.register_worker("w1", "h", "1", 1)
    w2, _ = farm.register_worker("w2", "h", "1", 1)
    b = bake(farm, 1)
    g1 = farm.lease(w1)
    farm.clock_.t += 11
    g2 = farm.lease(w2)  # expires g1 first, then leases the job again
    assert g2.job["job_id"] == g1.job["job_id"]
    with pytest.raises(Conflict):
        farm.complete(w1, g1.lease_id, "a" * 64, 1)
    assert farm.complete(w2, g2.lease_id, "a" * 64, 1) == ("created", None)
    assert farm.complete(w1, g1.lease_id, "a" * 64, 1) == ("identical", None)
    assert farm.jobs(b)[0]["failures"] == 1


def test_bad_input_fails_the_bake_at_once_without_blocklisting(farm):
    """Row 2: bad input is deterministic: no retry on another worker, nobody blocklisted."""
    w1, _ = farm.register_worker("w1", "h", "1", 1)
    w2, _ = farm.register_worker("w2", "h", "1", 1)
    b = bake(farm, 3)
    other = farm.lease(w2)
    g = farm.lease(w1)
    why = "zones/x/geometry/a.glb: accessor 3 past its buffer"
    assert farm.fail(w1, g.lease_id, why, bad_input=True) == "failed"
    d = farm.bake(b)
    assert d["state"] == "failed"
    assert f"{g.job['job_id']} failed: bad input: {why}" in d["message"], d["message"]
    jobs_ = {j["name"]: j for j in farm.jobs(b)}
    assert (jobs_[g.job["job_id"]]["state"], jobs_[g.job["job_id"]]["failures"]) == ("failed", 1)
    assert {j["state"] for n, j in jobs_.items() if n != g.job["job_id"]} == {"cancelled"}
    assert farm.heartbeat(w2, other.lease_id, 1, 1)[0] == "abort"
    assert exclusions(farm) == ([], [])
    assert not any(k == "worker_blocklisted" for k, _ in farm.events)
    assert [a["outcome"] for a in farm.attempts(b) if a["lease_id"] == g.lease_id] == ["bad_input"]
    # the workers are fine for the next bake
    b2 = bake(farm, 1, prefix="k")
    g2 = farm.lease(w1)
    assert g2.bake_id == b2


def test_a_job_no_online_worker_may_take_fails_naming_them(farm):
    """Row 2: the only worker failed the job: nobody may take it -> it fails at once with a
    message that names the worker and its failure (it used to hang in running)."""
    w, _ = farm.register_worker("solo", "h", "1", 1)
    b = bake(farm, 2)
    g = farm.lease(w)
    assert farm.fail(w, g.lease_id, "segfault in embree") == "failed"
    d = farm.bake(b)
    assert d["state"] == "failed"
    assert "j0 failed: no worker may take it" in d["message"], d["message"]
    assert f"worker solo ({w[:8]}) failed: segfault in embree" in d["message"]
    assert [j["state"] for j in farm.jobs(b)] == ["failed", "cancelled"]


def test_a_job_every_worker_is_excluded_from_or_blocked_on_fails(farm):
    w1, _ = farm.register_worker("w1", "h", "1", 1)
    w2, _ = farm.register_worker("w2", "h", "1", 1)
    b = bake(farm, 3)
    assert farm.fail(w1, farm.lease(w1).lease_id, "oom j0") == "queued"  # w2 may take j0
    assert farm.fail(w1, farm.lease(w1).lease_id, "oom j1") == "queued"  # w1: blocklisted on the bake
    g = farm.lease(w2)
    assert g.job["job_id"] == "j0"
    assert farm.fail(w2, g.lease_id, "oom again") == "failed"
    d = farm.bake(b)
    assert d["state"] == "failed" and "j0 failed: no worker may take it" in d["message"], d["message"]
    assert f"worker w1 ({w1[:8]}) failed: oom j0" in d["message"]
    assert f"worker w2 ({w2[:8]}) failed: oom again" in d["message"]


def test_lost_workers_do_not_count_and_no_worker_online_waits(farm):
    w1, _ = farm.register_worker("w1", "h", "1", 1)
    w2, _ = farm.register_worker("w2", "h", "1", 1)  # never seen again
    b = bake(farm, 2)
    farm.clock_.t += 5
    g = farm.lease(w1)
    assert farm.fail(w1, g.lease_id, "crash") == "queued"  # w2 (seen 5 s ago) may still take it
    assert farm.fail_unrunnable() == 0
    farm.clock_.t += 6  # w2 is lost now (not seen for 11 s > the lease)
    assert {w["name"]: w["state"] for w in farm.list_workers()} == {"w1": "online", "w2": "lost"}
    assert farm.fail_unrunnable() == 1  # the sweep notices: w1 is the only one left, and excluded
    d = farm.bake(b)
    assert d["state"] == "failed" and f"worker w1 ({w1[:8]}) failed: crash" in d["message"], d["message"]
    assert "w2" not in d["message"]
    # no worker online at all: a bake waits, and says why
    farm.clock_.t += 100
    b2 = bake(farm, 1, prefix="k")
    assert farm.fail_unrunnable() == 0
    assert (farm.bake(b2)["state"], farm.bake(b2)["message"]) == ("queued", WAITING_NO_WORKER)
    w3, _ = farm.register_worker("w3", "h", "1", 1)
    farm.fail_unrunnable()
    assert farm.bake(b2)["message"] == ""
    assert farm.lease(w3).bake_id == b2


def test_a_scheduler_restart_graces_every_lease(engine):
    """Row 3: a restart extends the live leases: an outage is charged to nobody."""
    clock = Clock()
    farm = make_farm(engine, clock)
    w, _ = farm.register_worker("w", "h", "1", 1)
    b = bake(farm, 2)
    g1, g2 = farm.lease(w), farm.lease(w)
    clock.t += 300  # the scheduler is down far past every lease
    farm = make_farm(engine, clock)  # the new process
    assert farm.grace_leases() == 2
    assert farm.heartbeat(w, g1.lease_id, 1, 1)[0] == "continue"
    clock.t += 9  # g2 has a full lease from the restart
    assert farm.expire_leases() == 0
    assert farm.complete(w, g2.lease_id, "a" * 64, 1) == ("created", None)
    assert farm.complete(w, g1.lease_id, "b" * 64, 1) == ("created", None)
    assert farm.bake(b)["state"] == "done"
    assert [j["failures"] for j in farm.jobs(b)] == [0, 0]
    assert {a["outcome"] for a in farm.attempts(b)} == {"done"}


def test_a_gap_in_the_sweep_is_an_outage_not_an_expiry(farm):
    """Row 3: the process was stopped (SIGSTOP) longer than the lease: whatever call comes
    first after it (here a heartbeat, before the sweep) finds the lease graced."""
    w, _ = farm.register_worker("w", "h", "1", 1)
    b = bake(farm, 1)
    g = farm.lease(w)
    farm.sweep(period=1.0)
    farm.clock_.t += 60
    assert farm.heartbeat(w, g.lease_id, 1, 1)[0] == "continue"
    assert farm.sweep(period=1.0) == {"expired": 0, "failed": 0}
    # a worker that then really goes away is charged as usual
    for _ in range(11):
        farm.clock_.t += 1
        farm.sweep(period=1.0)
    assert farm.jobs(b)[0]["failures"] == 1 and farm.jobs(b)[0]["state"] == "queued"


def test_worker_states(farm):
    """Row 9: a worker not seen for more than a lease is ``lost`` (it stayed ``online`` for a
    lease + 60 s before)."""
    w, _ = farm.register_worker("w", "h", "1", 1)
    gone, _ = farm.register_worker("gone", "h", "1", 1)
    bake(farm, 1)

    def states():
        return {x["name"]: (x["state"], x["online"]) for x in farm.list_workers()}

    assert states() == {"w": ("online", True), "gone": ("online", True)}
    g = farm.lease(w)
    assert states()["w"] == ("busy", True)
    farm.clock_.t += 5
    assert farm.heartbeat(w, g.lease_id, 1, 1)[0] == "continue"
    farm.clock_.t += 5.5
    assert states() == {"w": ("busy", True), "gone": ("lost", False)}
    assert farm.stats()["workers"] == {"online": 0, "busy": 1, "lost": 1, "signed_off": 0}
    assert farm.stats()["workers_online"] == 1
    farm.sign_off(w)
    assert states()["w"] == ("signed_off", False)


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


def test_after_a_restart_workers_online_before_it_count_for_a_lease(engine):
    """Row 2 and 3: right after a restart nobody has been seen yet; a job is not failed for
    want of workers that had no chance to come back."""
    clock = Clock()
    farm = make_farm(engine, clock)
    w1, _ = farm.register_worker("w1", "h", "1", 1)
    w2, _ = farm.register_worker("w2", "h", "1", 1)
    b = bake(farm, 2)
    clock.t += 300
    farm = make_farm(engine, clock)
    farm.grace_leases()
    g = farm.lease(w1)
    assert farm.fail(w1, g.lease_id, "crash") == "queued"  # w2 was online when the scheduler stopped
    assert farm.fail_unrunnable() == 0
    clock.t += 11  # a lease after the restart: w1 is back, w2 never came back
    assert farm.lease(w1).job["job_id"] == "j1"
    assert farm.fail_unrunnable() == 1
    assert "no worker may take it" in farm.bake(b)["message"]


def test_a_stop_before_the_first_sweep_is_an_outage_too(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    bake(farm, 1)
    farm.grace_leases(sweep_period=1.0)  # the service starts (and will sweep every second)
    g = farm.lease(w)
    farm.clock_.t += 60  # stopped before its first sweep
    assert farm.sweep(period=1.0) == {"expired": 0, "failed": 0}
    assert farm.heartbeat(w, g.lease_id, 1, 1)[0] == "continue"
