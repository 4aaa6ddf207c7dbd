"""The queue of waiting leases (services/bakefarm_service/dispatch.py), on SQLite and PostgreSQL:
long polls that found no job ask the database nothing while they wait; when jobs come, one
dispatcher leases for them in arrival order and stops when the queue is empty, so a bake of 8
jobs with 60 workers waiting costs about 8 leases, not 60; every job goes to exactly one waiter
and the others keep waiting until their poll ends (204).  A worker excluded from the queued job
does not keep it from the others."""

from __future__ import annotations

import asyncio
import json

from farmkit import REPO, WORKER_TOKEN

from bakefarm_tools.farm_sim import AsyncSimulatedWorker, height_jobs

WAITERS = 60
JOBS = 8


def _count_leases(farm) -> list[str]:
    """Every Farm.lease the scheduler makes, by worker."""
    st = farm.state
    calls: list[str] = []
    real = st.farm.lease

    def counted(worker_id):
        calls.append(worker_id)
        return real(worker_id)

    st.farm.lease = counted
    return calls


def _bake(farm, n: int, key: str) -> None:
    template = json.loads((REPO / "baker-worker/tests/fixtures/jobs/height-required.json").read_text())
    farm.state.farm.create_bake(
        zone="queue",
        tod=None,
        product="height",
        quality="preview",
        source="commit",
        jobs=height_jobs(template, 0, n, prefix=key),
        key=key * 64,
        assemble=False,
    )
    farm.state.notifier.notify()  # as POST /bakes does (the Farm's on_queued)


def test_waiting_long_polls_ask_nothing_and_one_dispatcher_hands_out_the_jobs(farm):
    calls = _count_leases(farm)
    waiting = lambda: len(farm.state.lease_queue.waiting) if farm.state.lease_queue else 0  # noqa: E731

    async def main():
        workers = [AsyncSimulatedWorker(farm.url, WORKER_TOKEN, f"w{i}") for i in range(WAITERS)]
        for w in workers:
            await w.register()
        polls = [asyncio.ensure_future(w.lease(wait=12)) for w in workers]
        while waiting() < WAITERS:
            await asyncio.sleep(0.05)
        asked_before = len(calls)
        await asyncio.sleep(3.0)  # a quiet spell: the dispatcher looks every 2 s, the waiters never
        quiet = len(calls) - asked_before
        asked = len(calls)
        await asyncio.get_running_loop().run_in_executor(None, _bake, farm, JOBS, "a")
        while waiting() > WAITERS - JOBS:
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.5)
        handing_out = len(calls) - asked
        answers = await asyncio.gather(*polls)
        for w in workers:
            w.close()
        return quiet, handing_out, answers

    quiet, handing_out, answers = asyncio.run(main())
    assert asked_ok(quiet, 3), f"{quiet} leases asked in a quiet 3 s with {WAITERS} long polls waiting"
    parallel = farm.state.notifier.parallel
    # every job leased once; the dispatcher stops at the first lease that found nothing (up to
    # `parallel` were already under way)
    assert JOBS <= handing_out <= JOBS + parallel + 1, handing_out  # + has_leasable: not a lease
    granted = [a for st, a in answers if st == 200]
    assert len(granted) == JOBS
    assert len({a["job"]["job_id"] for a in granted}) == JOBS
    assert sorted(st for st, _ in answers).count(204) == WAITERS - JOBS


def asked_ok(quiet: int, seconds: float) -> bool:
    return quiet <= seconds / 2.0 + 1  # the dispatcher's look every RECHECK_S (2 s), one lease each


def test_a_waiter_excluded_from_the_job_does_not_keep_it_from_the_others(farm):
    async def main():
        first, second = (AsyncSimulatedWorker(farm.url, WORKER_TOKEN, n) for n in ("excluded", "other"))
        await first.register()
        await second.register()
        await asyncio.get_running_loop().run_in_executor(None, _bake, farm, 1, "b")
        st, lease = await first.lease(wait=0)
        assert st == 200
        # the first worker fails the job: it may never have it again, and it waits first in line
        st, _ = first._decode(
            *await first.conn.request(
                "POST",
                f"/api/v1/leases/{lease['lease_id']}/failure",
                json.dumps({"message": "boom"}).encode(),
                {**first.auth, "Content-Type": "application/json"},
            )
        )
        assert st == 200
        # (the failure requeued the job and notified: let that pass before the two wait)
        st, _ = await first.lease(wait=0)
        assert st == 204
        poll_first = asyncio.ensure_future(first.lease(wait=6))
        while farm.state.lease_queue is None or len(farm.state.lease_queue.waiting) != 1:
            await asyncio.sleep(0.02)  # the excluded worker waits first in line
        poll_second = asyncio.ensure_future(second.lease(wait=6))
        got = await poll_second
        first_got = await poll_first
        first.close()
        second.close()
        return got, first_got

    (st, got), (first_st, _) = asyncio.run(main())
    assert st == 200 and got["job"]["job_id"].startswith("b")
    assert first_st == 204
