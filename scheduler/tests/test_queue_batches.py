"""bakefarm.queue batch leases (issue 14): several jobs per lease call, several leases per
heartbeat, each job still owned, heartbeated, expired and requeued on its own -- on a real
SQLite file and a real PostgreSQL, with a controlled clock."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from bakefarm.queue.machine import MAX_BATCH, Conflict

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "farm"))
from farmkit import postgres  # noqa: E402,F401  (the PostgreSQL cluster fixture)
from test_queue import Clock, bake, engine, make_farm  # noqa: E402,F401  (engine: the SQLite/PostgreSQL fixture)


@pytest.fixture
def farm(engine):  # noqa: F811
    return make_farm(engine, Clock())


def test_a_batch_takes_the_next_jobs_of_one_bake_each_with_its_own_lease(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    b = bake(farm, 5)
    grants = farm.lease_batch(w, 3)
    assert [g.job["job_id"] for g in grants] == ["j0", "j1", "j2"]  # in the bake's order
    assert len({g.lease_id for g in grants}) == 3 and all(len(g.lease_id) == 32 for g in grants)
    assert {g.bake_id for g in grants} == {b} and farm.bake(b)["state"] == "running"
    assert [k for k, _ in farm.events].count("leased") == 3
    rest = farm.lease_batch(w, 8)  # fewer left than asked
    assert [g.job["job_id"] for g in rest] == ["j3", "j4"]
    assert farm.lease_batch(w, 8) == []
    attempts = farm.attempts(b)
    assert sorted(a["lease_id"] for a in attempts) == sorted(g.lease_id for g in grants + rest)
    for g in grants + rest:
        assert farm.complete(w, g.lease_id, "a" * 64, 1) == ("created", None)
    assert farm.bake(b)["state"] == "done"
    with pytest.raises(ValueError):
        farm.lease_batch(w, MAX_BATCH + 1)


def test_a_batch_takes_no_more_than_its_part_among_the_workers_online(farm):
    """The end of a bake must not wait on one worker holding the last jobs."""
    w1, _ = farm.register_worker("w1", "h", "1", 1)
    w2, _ = farm.register_worker("w2", "h", "1", 1)
    bake(farm, 7)
    assert len(farm.lease_batch(w1, 8)) == 3  # 7 queued, 2 online
    assert len(farm.lease_batch(w2, 8)) == 2  # 4 queued
    assert len(farm.lease_batch(w1, 8)) == 1  # 2 queued
    farm.sign_off(w2)  # its 2 go back; w1 alone is online
    assert len(farm.lease_batch(w1, 8)) == 3


def test_a_batch_advances_the_fair_share_once_per_job(farm):
    """An artist's bake (priority 10) and a commit bake (1): batches of 5 give the commit bake one
    batch in every 11 (the same 10 : 1 the single leases keep, in jobs)."""
    w, _ = farm.register_worker("w", "h", "1", 1)
    c = bake(farm, 40, "commit", "c")
    a = bake(farm, 200, "artist", "a")
    order = []
    for _ in range(22):
        grants = farm.lease_batch(w, 5)
        assert len({g.bake_id for g in grants}) == 1 and len(grants) == 5
        order.append("a" if grants[0].bake_id == a else "c")
        for g in grants:
            farm.complete(w, g.lease_id, "0" * 64, 1)
    assert order[0] == "a" and order.count("c") == 2, "".join(order)
    assert farm.bake(c)["state"] == "running"


def test_each_lease_of_a_batch_expires_and_is_requeued_on_its_own(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    b = bake(farm, 3)
    g0, g1, g2 = farm.lease_batch(w, 3)
    farm.clock_.t += 6
    # one heartbeat renews two of them; the third is not renewed and expires alone
    answers = farm.heartbeat_batch(w, [(g0.lease_id, 1, 2), (g1.lease_id, 1, 2)])
    assert [(a.lease_id, a.status, a.action) for a in answers] == [(g0.lease_id, 200, "continue"),
                                                                   (g1.lease_id, 200, "continue")]
    assert answers[0].lease_expiry == farm.clock_.t + 10
    farm.clock_.t += 5
    assert farm.expire_leases() == 1
    states = {j["name"]: (j["state"], j["failures"]) for j in farm.jobs(b)}
    assert states == {"j0": ("leased", 0), "j1": ("leased", 0), "j2": ("queued", 1)}
    # the lost one answers 409 in its place, the held ones go on
    answers = farm.heartbeat_batch(w, [(g0.lease_id, 2, 2), (g2.lease_id, 1, 2), (g1.lease_id, 2, 2),
                                       ("f" * 32, 0, 0)])
    assert [a.status for a in answers] == [200, 409, 200, 404]
    assert answers[1].action is None and "no longer held" in answers[1].detail
    with pytest.raises(Conflict):
        farm.heartbeat(w, g2.lease_id, 1, 2)
    # another worker's lease: 403 for that one only
    other, _ = farm.register_worker("o", "h", "1", 1)
    (g3,) = farm.lease_batch(other, 2)
    assert g3.job["job_id"] == "j2"
    answers = farm.heartbeat_batch(w, [(g3.lease_id, 0, 0), (g0.lease_id, 2, 2)])
    assert [a.status for a in answers] == [403, 200]
    for who, g in ((w, g0), (w, g1), (other, g3)):
        assert farm.complete(who, g.lease_id, "a" * 64, 1)[0] == "created"
    assert farm.bake(b)["state"] == "done"


def test_a_batch_puts_expired_leases_back_first_and_a_cancelled_job_aborts(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    b = bake(farm, 2)
    first = farm.lease_batch(w, 2)
    farm.clock_.t += 11  # both expired: the next batch takes them again, as new leases
    again = farm.lease_batch(w, 2)
    assert [g.job["job_id"] for g in again] == ["j0", "j1"]
    assert not {g.lease_id for g in again} & {g.lease_id for g in first}
    assert [j["failures"] for j in farm.jobs(b)] == [1, 1]
    farm.cancel_bake(b)
    answers = farm.heartbeat_batch(w, [(g.lease_id, 1, 1) for g in again])
    assert [(a.status, a.action) for a in answers] == [(200, "abort"), (200, "abort")]


def test_sign_off_releases_every_lease_of_the_batch(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    b = bake(farm, 4)
    assert len(farm.lease_batch(w, 4)) == 4
    assert farm.sign_off(w) == 4
    assert {j["state"] for j in farm.jobs(b)} == {"queued"} and [j["failures"] for j in farm.jobs(b)] == [0] * 4
