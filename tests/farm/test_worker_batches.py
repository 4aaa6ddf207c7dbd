"""The real C++ worker takes batch leases when its jobs are small (issue 14): after a job that
took under a second it asks for up to --max-batch jobs, bakes them one after another (each its
own lease, heartbeat and upload) and every job is done exactly once.  On SQLite and PostgreSQL."""

from __future__ import annotations

import collections
import json

from farmkit import submit_zone, wait_bake
from test_farm_e2e import start_worker
from test_farm_e2e import stop as stop_process


def test_the_real_worker_bakes_small_jobs_in_batches_each_once(farm, zone, tmp_path):
    bakes = submit_zone(farm.url, zone, "noon", ("irradiance", "ao", "height"))
    proc = start_worker(farm.url, "batcher", tmp_path / "cache", "--max-batch", "4")
    try:
        done = [wait_bake(farm.url, b["bake_id"], timeout=180) for b in bakes]
    finally:
        stop_process(proc)
    assert [d["state"] for d in done] == ["done"] * 3, [d["message"] for d in done]
    q = farm.state.farm
    attempts = [a for b in bakes for a in q.attempts(b["bake_id"])]
    jobs = [j for b in bakes for j in q.jobs(b["bake_id"])]
    assert len(jobs) == 14
    # every job one attempt, done: nothing expired, lost or uploaded twice
    assert collections.Counter(a["outcome"] for a in attempts) == {"done": 14}
    assert sorted(a["job_id"] for a in attempts) == sorted(j["id"] for j in jobs)
    # the jobs of one batch were leased in one call: the same start time; the first lease is single
    starts = collections.Counter(a["started_at"] for a in attempts)
    assert max(starts.values()) >= 2, starts
    log = [json.loads(line) for line in (tmp_path / "batcher.log").read_text().splitlines() if line.startswith("{")]
    assert any(e.get("msg") == "leased a batch" for e in log)
