"""Dispatch stays exactly-once under load (issue 14): 2,000 jobs, 32 simulated workers leasing
at once on one scheduler, on SQLite and PostgreSQL.  Every job must run exactly once -- one
`done` attempt, its result recorded once in the database and stored once in the blob store --
and no job may be held by two workers at the same time.  Two workers sign off while holding a
lease (their jobs go back to the queue and run elsewhere) and some uploads are repeated (the
same bytes answer 200 and are not recorded twice).  Run with single leases and with batch
leases (8 jobs per lease call, one heartbeat for the batch, which also names a lease the worker
no longer holds: that one answers 409, the others go on)."""

from __future__ import annotations

import asyncio
import collections
import hashlib
import json
import time

import pytest
from farmkit import REPO, WORKER_TOKEN
from sqlalchemy import create_engine, text

from bakefarm.queue.db import normalise_url
from bakefarm_tools.farm_sim import AsyncSimulatedWorker, height_jobs, result_exr

JOBS = 2000
WORKERS = 32
BAKES = 4  # two commit bakes and two artist bakes: the fair share interleaves them
SIGN_OFF_AFTER = 5  # workers 0 and 1 sign off holding their 5th lease
REPEAT_EVERY = 25  # every 25th upload of a worker is sent twice
BATCH = 8  # jobs per lease call of the batch run


_RESULTS: dict[str, tuple[bytes, str]] = {}  # job id -> (result EXR, sha256), made once for both databases


def _queue(farm) -> dict[str, tuple[bytes, str]]:
    template = json.loads((REPO / "baker-worker/tests/fixtures/jobs/height-required.json").read_text())
    per = JOBS // BAKES
    expected = {}
    for b in range(BAKES):
        jobs = height_jobs(template, b * per, per, prefix="once")
        farm.state.farm.create_bake(zone="dispatch", tod=None, product="height", quality="preview",
                                    source="artist" if b % 2 else "commit", jobs=jobs, key=f"{b:064d}",
                                    assemble=False)
        for j in jobs:
            if j["job_id"] not in _RESULTS:
                data = result_exr(j)
                _RESULTS[j["job_id"]] = (data, hashlib.sha256(data).hexdigest())
            expected[j["job_id"]] = _RESULTS[j["job_id"]]
    return expected


async def _run_workers(url: str, expected: dict, batch: int) -> dict:
    granted: list[tuple[str, str, str]] = []  # (worker id, lease id, job id)
    holder: dict[str, str] = {}  # job id -> the worker holding it now
    overlaps: list[str] = []
    created: collections.Counter = collections.Counter()
    answers: collections.Counter = collections.Counter()
    released: list[str] = []
    uploads = [0]
    lost_beats: list[tuple[int, object]] = []  # a batch heartbeat's answer for a lease already done
    deadline = time.monotonic() + 300

    async def one(i: int) -> None:
        w = AsyncSimulatedWorker(url, WORKER_TOKEN, f"sim-{i}")
        await w.register()
        n = 0
        last_done: str | None = None
        try:
            while time.monotonic() < deadline:
                st, d = await w.lease(0, max_jobs=batch)
                if st == 204:
                    if sum(created.values()) >= JOBS:
                        return
                    await asyncio.sleep(0.05)  # a released job may still come back
                    continue
                assert st == 200, (st, d)
                leases = [d, *d["more"]] if batch > 1 else [d]
                assert "more" in d if batch > 1 else "more" not in d
                for x in leases:
                    lid, job_id = x["lease_id"], x["job"]["job_id"]
                    granted.append((w.worker_id, lid, job_id))
                    if job_id in holder:
                        overlaps.append(f"{job_id} leased to {w.worker_id} while {holder[job_id]} holds it")
                    holder[job_id] = w.worker_id
                n += 1
                if i < 2 and n == SIGN_OFF_AFTER:  # every lease it holds goes back
                    for x in leases:
                        del holder[x["job"]["job_id"]]
                        released.append(x["job"]["job_id"])
                    st, _ = await w.sign_off()
                    assert st == 204
                    await w.register()  # a new session goes on leasing
                    last_done = None
                    continue
                if batch > 1:
                    ids = [x["lease_id"] for x in leases]
                    stale = [last_done] if last_done is not None and n % 4 == 0 else []
                    st, d = await w.heartbeat_batch(ids + stale)
                    assert st == 200, (st, d)
                    assert [(x["lease_id"], x["status"], x["action"]) for x in d["leases"][:len(ids)]] == [
                        (lid, 200, "continue") for lid in ids], d
                    lost_beats.extend((x["status"], x["action"]) for x in d["leases"][len(ids):])
                else:
                    st, d = await w.heartbeat(leases[0]["lease_id"])
                    assert st == 200 and d["action"] == "continue", (st, d)
                for x in leases:
                    lid, job_id = x["lease_id"], x["job"]["job_id"]
                    data, sha = expected[job_id]
                    del holder[job_id]
                    st, d = await w.upload(lid, data, sha)
                    assert st == 201 and d["sha256"] == sha, (st, d)
                    created[job_id] += 1
                    last_done = lid
                    uploads[0] += 1
                    if uploads[0] % REPEAT_EVERY == 0:
                        st, d = await w.upload(lid, data, sha)
                        answers[st] += 1
        finally:
            w.close()

    await asyncio.gather(*[one(i) for i in range(WORKERS)])
    return {"granted": granted, "overlaps": overlaps, "created": created, "repeats": answers, "released": released,
            "lost_beats": lost_beats}


@pytest.mark.parametrize("batch", [1, BATCH], ids=["single", "batch"])
def test_2000_jobs_on_32_workers_each_run_exactly_once(farm, db_url, batch):
    expected = _queue(farm)
    seen = asyncio.run(_run_workers(farm.url, expected, batch))

    # the workers' view: every job uploaded (201) exactly once, never held by two at a time
    assert seen["overlaps"] == []
    assert len(seen["created"]) == JOBS and set(seen["created"].values()) == {1}
    assert 2 <= len(seen["released"]) <= 2 * batch
    assert seen["repeats"] and set(seen["repeats"]) == {200}, seen["repeats"]  # identical: not recorded again
    if batch > 1:  # the lease already done answered 409 in its place; the batch's own ones went on
        assert seen["lost_beats"] and set(seen["lost_beats"]) == {(409, None)}, seen["lost_beats"]
    leases = [g[1] for g in seen["granted"]]
    assert len(leases) == len(set(leases)) == JOBS + len(seen["released"])

    # the database: every job done once, with its result; one attempt per lease granted
    engine = create_engine(normalise_url(db_url))
    try:
        with engine.connect() as c:
            jobs = c.execute(text("SELECT name, state, result_sha256, leases FROM jobs")).all()
            attempts = c.execute(text("SELECT a.lease_id, j.name, a.worker_id, a.outcome FROM attempts a "
                                      "JOIN jobs j ON j.id = a.job_id")).all()
            bakes = c.execute(text("SELECT state FROM bakes")).scalars().all()
    finally:
        engine.dispose()
    assert len(jobs) == JOBS
    assert {j.state for j in jobs} == {"done"}
    assert {j.name: j.result_sha256 for j in jobs} == {k: v[1] for k, v in expected.items()}
    times_released = collections.Counter(seen["released"])  # both may have held the same job
    assert {j.name: j.leases for j in jobs} == {k: 1 + times_released[k] for k in expected}
    done = collections.Counter(a.name for a in attempts if a.outcome == "done")
    assert len(done) == JOBS and set(done.values()) == {1}
    assert sorted(a.outcome for a in attempts if a.outcome != "done") == ["released"] * len(seen["released"])
    assert {(a.worker_id, a.lease_id, a.name) for a in attempts} == set(seen["granted"])
    assert bakes == ["done"] * BAKES

    # the blob store: each result stored once, byte for byte, and nothing else
    store = farm.state.store
    for data, sha in expected.values():
        assert store.get_bytes(sha) == data
    stored = [p for p in store.root.rglob("*") if p.is_file() and p.parent.name != "tmp"]
    assert sorted(p.name for p in stored) == sorted(sha for _, sha in expected.values())
