"""End to end: a real uvicorn scheduler and real C++ workers (`bakefarm-worker run`) on loopback
bake a small example zone; the result must be byte-identical to `bakefarm bake` of the same zone.
On SQLite and PostgreSQL.  A missing worker build fails these tests (the ``worker`` fixture)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import httpx
import pytest
from farmkit import BAKEFARM, WORKER_TOKEN, ServeProcess, submit_zone, submitter, wait_bake, wait_until
from farmkit import stop_process as stop

REPO = Path(__file__).resolve().parents[2]
PRODUCT_FILES = {"irradiance": "irradiance.exr", "ao": "ao.exr", "height": "height.exr"}


def _worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


@pytest.fixture(autouse=True)
def _worker_is_built(worker):
    """Every test here runs real workers: a missing or broken build fails, never skips."""
    r = subprocess.run([str(worker), "run", "--help"], capture_output=True, text=True)
    assert r.returncode == 0, f"{worker} run --help: {r.returncode} {r.stderr}"


def small_harbour(dest: Path) -> Path:
    """The example zone "harbour" at 64 texels, 7 levels, 32-texel tiles: 10 irradiance, 10 ao, 4 height jobs."""
    from bakefarm_tools.examples import PROCEDURAL_ZONES

    gen, desc = PROCEDURAL_ZONES["harbour"]
    z = dest / "zones" / "harbour"
    gen().write(z, desc)
    t = (z / "zone.toml").read_text()
    t = t.replace("resolution = 512", "resolution = 64")
    t = t.replace("levels = [1, 3, 6, 10, 16, 25, 40, 70, 120]", "levels = [1, 3, 6, 10, 16, 25, 40]")
    t = t.replace("[bake]\n", "[bake]\ntile_size = 32\n")
    assert "resolution = 64" in t and "tile_size = 32" in t
    (z / "zone.toml").write_text(t)
    return z


@pytest.fixture(scope="session")
def harbour(tmp_path_factory, worker):
    """The zone and local reference bakes (`bakefarm bake`) at 4 and 256 samples."""
    base = tmp_path_factory.mktemp("harbour")
    z = small_harbour(base)
    refs = {}
    for samples, products in ((4, "irradiance,ao,height"), (256, "irradiance")):
        out = base / f"local-{samples}"
        subprocess.run([BAKEFARM, "bake", str(z), "--tod", "noon", "--out", str(out),
                        "--samples", str(samples), "--threads", "2", "--products", products, "--no-progress",
                        "--worker", str(worker)], check=True, capture_output=True, timeout=300)
        refs[samples] = out
    return z, refs


def assert_same_as_local(result_dir: Path, local: Path, product: str) -> int:
    names = sorted(p.relative_to(local / "slices").as_posix() for p in (local / "slices").glob(f"{product}_L*.exr"))
    assert names
    for n in names:
        assert (result_dir / "slices" / n).read_bytes() == (local / "slices" / n).read_bytes(), n
    tex = PRODUCT_FILES[product]
    assert (local / tex).is_file()
    assert (result_dir / tex).read_bytes() == (local / tex).read_bytes(), tex
    return len(names) + 1


def start_worker(url: str, name: str, cache: Path, *extra: str) -> subprocess.Popen:
    log = open(cache.parent / f"{name}.log", "ab")
    return subprocess.Popen([str(_worker_exe()), "run", "--server", url, "--token", WORKER_TOKEN, "--name", name,
                             "--cache", str(cache), "--threads", "1", "--wait", "2", "--backoff-max", "2", *extra],
                            stdout=log, stderr=subprocess.STDOUT)


def test_two_real_workers_bake_byte_identical_to_local(start_farm, harbour, tmp_path):
    zone, refs = harbour
    farm = start_farm(heartbeat_interval_s=1.0, lease_seconds=10.0)
    env = {**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN, "BAKEFARM_WORKER": str(_worker_exe())}
    # `bakefarm worker --count 2` starts the two C++ workers
    (tmp_path / "cache").mkdir()
    workers = subprocess.Popen([BAKEFARM, "worker", "--count", "2", "--server", farm.url,
                                "--", "--cache", str(tmp_path / "cache"), "--threads", "1", "--wait", "2"],
                               env=env, stdout=subprocess.DEVNULL, stderr=open(tmp_path / "workers.log", "wb"))
    try:
        # both online before the bake: on a loaded machine the second one once registered after
        # the tiny bake was done, and "both workers baked" failed for a reason not under test
        wait_until(lambda: len(httpx.get(farm.url + "/api/v1/workers").json()) >= 2, 60, "both workers register")
        bakes = submit_zone(farm.url, zone, "noon", ("irradiance", "ao", "height"), samples=4)
        checked = 0
        for b in bakes:
            d = wait_bake(farm.url, b["bake_id"], timeout=120)
            assert d["state"] == "done", d["message"]
            checked += assert_same_as_local(Path(d["result_dir"]), refs[4], b["product"])
        assert checked == 7 + 1 + 7 + 1 + 1 + 1
        ran = {a["worker_id"] for b in bakes for a in submitter_detail(farm.url, b["bake_id"])["attempts"]}
        assert len(ran) == 2, "both workers baked"
    finally:
        stop(workers)
    # SIGTERM reached both workers through `bakefarm worker`: they signed off
    wait_until(lambda: all(w["signed_off"] for w in httpx.get(farm.url + "/api/v1/workers").json()), 20, "sign-off")


def submitter_detail(url, bake_id):
    with submitter(url) as c:
        return c.get(f"/bakes/{bake_id}").json()


def test_kill_9_a_real_worker_mid_job_requeues_and_result_is_identical(start_farm, harbour, tmp_path):
    zone, refs = harbour
    farm = start_farm(heartbeat_interval_s=0.5, lease_seconds=2.0)
    victim = start_worker(farm.url, "victim", tmp_path / "cache-v")
    survivor = None
    try:
        def victim_id():
            ws = httpx.get(farm.url + "/api/v1/workers").json()
            return next((w["worker_id"] for w in ws if w["name"] == "victim"), None)

        vid = wait_until(victim_id, 30, "the victim registers")
        (bake,) = submit_zone(farm.url, zone, "noon", ("irradiance",), samples=256)

        def victim_mid_job():
            d = submitter_detail(farm.url, bake["bake_id"])
            return next((j for j in d["jobs_detail"] if j["state"] == "leased" and j["worker_id"] == vid
                         and j["level"] == 0), None)

        job = wait_until(victim_mid_job, 60, "the victim to lease a level-0 job")
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=10)
        survivor = start_worker(farm.url, "survivor", tmp_path / "cache-s")
        d = wait_bake(farm.url, bake["bake_id"], timeout=180)
        assert d["state"] == "done", d["message"]
        mine = [a for a in d["attempts"] if a["job_id"] == job["job_id"]]
        assert mine[0]["worker_id"] == vid and mine[0]["outcome"] == "expired"
        assert mine[-1]["outcome"] == "done" and mine[-1]["worker_id"] != vid
        assert sum(1 for a in d["attempts"] if a["outcome"] == "done") == bake["jobs"]
        assert_same_as_local(Path(d["result_dir"]), refs[256], "irradiance")
    finally:
        stop(victim)
        if survivor is not None:
            stop(survivor)


def _leased_job(url: str, bake_id: str, worker_id: str | None = None):
    d = submitter_detail(url, bake_id)
    return next((j for j in d["jobs_detail"] if j["state"] == "leased"
                 and (worker_id is None or j["worker_id"] == worker_id)), None)


def test_a_real_worker_stopped_past_its_lease_finishes_the_bake_alone(start_farm, harbour, tmp_path):
    """Row 2: the only worker, stopped (SIGSTOP) past its lease, used to be excluded from that
    job for good: the bake hung in running.  Now it gets the job again (or its late result is
    recorded) and the result is byte-identical."""
    zone, refs = harbour
    farm = start_farm(heartbeat_interval_s=0.5, lease_seconds=2.0)
    solo = start_worker(farm.url, "solo", tmp_path / "cache")
    try:
        (bake,) = submit_zone(farm.url, zone, "noon", ("irradiance",), samples=256)
        job = None
        for _ in range(10):  # stop it while it holds a lease (a job may finish just before the stop)
            leased = wait_until(lambda: _leased_job(farm.url, bake["bake_id"]), 120, "the worker to lease a job")
            solo.send_signal(signal.SIGSTOP)

            def ended(leased=leased):
                att = [a for a in submitter_detail(farm.url, bake["bake_id"])["attempts"]
                       if a["job_id"] == leased["job_id"]]
                return att[-1]["outcome"] if att and att[-1]["outcome"] else None

            if wait_until(ended, 60, "the stopped worker's lease to end") == "expired":
                job = leased
                break
            solo.send_signal(signal.SIGCONT)
        assert job is not None, "the worker was never stopped holding a lease"
        solo.send_signal(signal.SIGCONT)
        d = wait_bake(farm.url, bake["bake_id"], timeout=240)
        assert d["state"] == "done", d["message"]
        mine = [a["outcome"] for a in d["attempts"] if a["job_id"] == job["job_id"]]
        assert mine[-1] == "done" and mine.count("done") == 1, mine  # a late result counts as the done one
        assert_same_as_local(Path(d["result_dir"]), refs[256], "irradiance")
    finally:
        solo.send_signal(signal.SIGCONT)
        stop(solo)


def test_three_scheduler_outages_past_the_lease_with_a_real_worker(tmp_path, db_url, harbour):
    """Row 3: the scheduler is killed and restarted (same port), or stopped, past the lease three
    times while a real worker holds a lease; the bake completes byte-identical with 0 failures."""
    zone, refs = harbour
    # a lease long enough that a loaded machine's restart and the worker's reconnect fit in the
    # grace (the grace is one lease from the restart)
    lease = 6.0
    srv = ServeProcess(tmp_path, db_url, "--lease-seconds", str(lease), "--heartbeat-interval", "1").start()
    srv.extra = (*srv.extra, "--port", srv.url.rsplit(":", 1)[1])  # restarts keep the worker's URL
    w = None
    try:
        (bake,) = submit_zone(srv.url, zone, "noon", ("irradiance",), samples=256)
        w = start_worker(srv.url, "through", tmp_path / "cache")
        for outage in ("kill", "stop", "kill"):
            wait_until(lambda: _leased_job(srv.url, bake["bake_id"]), 120, "the worker to hold a lease")
            past_lease = time.time() + lease + 0.5  # the lease ends at most lease_seconds from now
            if outage == "kill":
                srv.kill()
                srv.proc = None
            else:
                srv.proc.send_signal(signal.SIGSTOP)
            wait_until(lambda past_lease=past_lease: time.time() > past_lease, 30, "the outage to pass the lease")
            if outage == "kill":
                srv.start()
            else:
                srv.proc.send_signal(signal.SIGCONT)
        d = wait_bake(srv.url, bake["bake_id"], timeout=240)
        assert d["state"] == "done", d["message"]
        assert [j["failures"] for j in d["jobs_detail"]] == [0] * bake["jobs"], d["attempts"]
        outcomes = [a["outcome"] for a in d["attempts"]]
        assert outcomes.count("done") == bake["jobs"] and set(outcomes) <= {"done", "released"}, d["attempts"]
        assert_same_as_local(Path(d["result_dir"]), refs[256], "irradiance")
    finally:
        if w is not None:
            stop(w)
        if srv.proc is not None and srv.proc.poll() is None:
            srv.proc.send_signal(signal.SIGCONT)
        srv.stop()
