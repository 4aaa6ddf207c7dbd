"""The farm's blob store on a real S3-compatible server: SeaweedFS (tests/farm/s3kit.py, built by
``make setup`` from the Go module proxy), on loopback.  The store's own contract, a bake by
real C++ workers with every blob in the bucket (byte-identical to ``bakefarm bake``), and the
S3 server stopped mid-bake: 503 on /health naming the store, 507 to the uploads, nothing lost,
the same bake finishing once the server is back.  On SQLite and PostgreSQL."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from farmkit import BAKEFARM, WORKER_TOKEN, json_lines, submit_zone, wait_bake, wait_until
from s3kit import CREDENTIALS, SeaweedS3
from test_farm_e2e import assert_same_as_local, small_harbour

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scheduler" / "tests"))
from test_store import SHA, _exercise  # noqa: E402 - the store contract every backend meets

REPO = Path(__file__).resolve().parents[2]


def _worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    with SeaweedS3(tmp_path_factory.mktemp("seaweedfs")) as server:
        yield server


@pytest.fixture
def aws_env(monkeypatch):
    for k, v in CREDENTIALS.items():
        monkeypatch.setenv(k, v)


@pytest.fixture(scope="module")
def harbour(tmp_path_factory):
    """The small harbour zone and its local bake (`bakefarm bake`, 4 samples, irradiance)."""
    base = tmp_path_factory.mktemp("harbour")
    z = small_harbour(base)
    subprocess.run([BAKEFARM, "bake", str(z), "--tod", "noon", "--out", str(base / "local"), "--samples", "4",
                    "--threads", "2", "--products", "irradiance", "--no-progress", "--worker", str(_worker_exe())],
                   check=True, capture_output=True, timeout=300)
    return z, base / "local"


def _workers(url: str, tmp: Path, n: int = 2) -> list[subprocess.Popen]:
    out = []
    for i in range(n):
        cache = tmp / f"cache{i}"
        cache.mkdir(exist_ok=True)
        out.append(subprocess.Popen(
            [str(_worker_exe()), "run", "--server", url, "--name", f"w{i}", "--cache", str(cache), "--threads", "1",
             "--wait", "2", "--backoff-initial", "0.2", "--backoff-max", "1"],
            env={**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN},
            stdout=open(tmp / f"w{i}.log", "ab"), stderr=subprocess.STDOUT))
    return out


def _stop_all(procs) -> None:
    from farmkit import stop_process

    for p in procs:
        stop_process(p, timeout=10)


def test_s3_store_contract_on_seaweedfs(s3, tmp_path):
    from bakefarm.store import S3Store

    store = S3Store("bakefarm-contract", "farm/blobs", client=s3.client(), create_bucket=True)
    _exercise(store, tmp_path)
    assert store.key(SHA) == f"farm/blobs/{SHA[:2]}/{SHA}"
    assert s3.keys("bakefarm-contract") == {f"farm/blobs/{SHA[:2]}/{SHA}"}


def test_s3_store_from_its_settings_string_on_seaweedfs(s3, aws_env, tmp_path):
    from bakefarm.store import S3Store, open_store

    store = open_store(s3.store_spec("bakefarm-spec", "p"))
    assert isinstance(store, S3Store) and store.prefix == "p/"
    big = tmp_path / "big.bin"
    big.write_bytes(os.urandom(9 << 20))  # over boto's multipart threshold: a multipart upload
    sha = store.put_file(big)
    assert sha == hashlib.sha256(big.read_bytes()).hexdigest() and store.size(sha) == 9 << 20
    assert store.get_file(sha, tmp_path / "back.bin").read_bytes() == big.read_bytes()
    store.probe()


def test_farm_bakes_on_seaweedfs_byte_identical(start_farm, s3, aws_env, harbour, tmp_path):
    zone, local = harbour
    bucket = f"farm-{os.getpid()}-{tmp_path.name[-12:]}".lower().replace("_", "-")
    farm = start_farm(store=s3.store_spec(bucket, "prefix"), heartbeat_interval_s=1.0, lease_seconds=10.0)
    assert httpx.get(farm.url + "/api/v1/health").status_code == 200
    workers = _workers(farm.url, tmp_path)
    try:
        (bake,) = submit_zone(farm.url, zone, "noon", ("irradiance",), samples=4)
        d = wait_bake(farm.url, bake["bake_id"], timeout=180)
        assert d["state"] == "done", d["message"]
        assert_same_as_local(Path(d["result_dir"]), local, "irradiance")
    finally:
        _stop_all(workers)
    keys = s3.keys(bucket)
    # the zone's inputs, every tile result and every output are objects in the bucket
    used = [zone / "zone.toml", zone / "lighting" / "noon.toml", *(zone / "geometry").iterdir()]
    inputs = {hashlib.sha256(p.read_bytes()).hexdigest() for p in used}
    outputs = {o["sha256"] for o in d["outputs"]}
    assert {f"prefix/{s[:2]}/{s}" for s in inputs | outputs} <= keys
    assert len(keys) >= len(inputs | outputs) + bake["jobs"]


def test_s3_server_stopped_mid_bake_507_then_the_bake_finishes(aws_env, harbour, tmp_path):
    """On SQLite only: the store's behaviour does not depend on the database, and the workers
    wait the 507's Retry-After (30 s) before they try again."""
    from farmkit import ThreadServer, make_settings

    zone, local = harbour
    server = SeaweedS3(tmp_path / "seaweedfs").start()
    farm = None
    try:
        farm = ThreadServer(make_settings(tmp_path, f"sqlite:///{tmp_path / 'farm.db'}",
                                          store=server.store_spec("farm-outage", "p"), heartbeat_interval_s=0.5,
                                          lease_seconds=30.0, health_probe_s=0))
        (bake,) = submit_zone(farm.url, zone, "noon", ("irradiance",), samples=4)
        server.stop()  # the store goes away before any result is uploaded
        h = httpx.get(farm.url + "/api/v1/health", timeout=60)
        assert h.status_code == 503 and h.json()["field"] == "store", h.text
        workers = _workers(farm.url, tmp_path)
        try:
            # the workers lease jobs and fetch their inputs through the scheduler: 507, and they retry
            def answered_507():
                return [e for i in range(2) for e in json_lines(tmp_path / f"w{i}.log")
                        if e.get("status") == 507 and e.get("call") in ("blob", "upload")]

            wait_until(answered_507, 120, "a worker's call to be answered 507")
            detail = httpx.get(f"{farm.url}/api/v1/bakes/{bake['bake_id']}").json()
            assert detail["state"] == "running" and all(a["outcome"] in (None, "done") for a in detail["attempts"])
            server.start()
            d = wait_bake(farm.url, bake["bake_id"], timeout=240)
            assert d["state"] == "done", d["message"]
            assert_same_as_local(Path(d["result_dir"]), local, "irradiance")
            assert sum(1 for a in d["attempts"] if a["outcome"] == "done") == bake["jobs"]
            assert not any(a["outcome"] in ("rejected", "failed", "expired") for a in d["attempts"]), d["attempts"]
        finally:
            _stop_all(workers)
    finally:
        if farm is not None:
            farm.stop()
        server.stop()
