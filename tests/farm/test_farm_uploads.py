"""What comes in through the doors: result uploads checked down to the pixels (issue 9 row 4),
bounded submissions (row 5), streamed blobs (row 6).  Real server, SQLite and PostgreSQL."""

from __future__ import annotations

import hashlib
import os
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import OpenImageIO as oiio
from farmkit import WORKER_TOKEN, make_zone, submit_zone, submitter, wait_bake, wait_until

from bakefarm_tools.farm_sim import SimulatedWorker, result_exr


def sim(url, name="sim") -> SimulatedWorker:
    w = SimulatedWorker(url, WORKER_TOKEN, name)
    w.register()
    return w


def rewrite(data: bytes, change) -> bytes:
    """The EXR ``data`` with its pixels passed through ``change(channels: dict) -> None``."""
    d = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
    with tempfile.TemporaryDirectory(dir=d) as td:
        src, dst = Path(td) / "a.exr", Path(td) / "b.exr"
        src.write_bytes(data)
        inp = oiio.ImageInput.open(str(src))
        spec = inp.spec()
        px = inp.read_image(0, spec.nchannels, oiio.FLOAT).reshape(spec.height, spec.width, spec.nchannels)
        inp.close()
        chans = {n: px[:, :, i] for i, n in enumerate(spec.channelnames)}
        change(chans)
        out = oiio.ImageOutput.create(str(dst))
        assert out.open(str(dst), spec)
        out.write_image(np.ascontiguousarray(px))
        out.close()
        return dst.read_bytes()


def _set(channel, value, where=(0, 0)):
    def change(ch):
        ch[channel][where] = value
    return change


def truncated(job):
    d = result_exr(job)
    return d[: len(d) - len(d) // 3]


def second_half_overwritten(job):
    d = result_exr(job)
    half = len(d) // 2
    return d[:half] + np.random.default_rng(7).bytes(len(d) - half)


# (name, bad bytes for the job, the check the 422 names)
CORRUPT = [
    ("truncated", truncated, "pixels"),
    # a tiny tile's header is half the file: the garbage may start in it
    ("second-half-overwritten", second_half_overwritten, ("header", "pixels")),
    ("nan-in-valid-texel", lambda job: rewrite(result_exr(job), _set("Y", np.nan)), "range"),
    ("ao-above-one", lambda job: rewrite(result_exr(job), _set("Y", 1.5, (1, 2))), "range"),
    ("valid-above-one", lambda job: rewrite(result_exr(job), _set("valid", 2.0)), "valid"),
    ("negative-n", lambda job: rewrite(result_exr(job), _set("n", -1.0)), "n"),
    ("wrong-channel", lambda job: result_exr(job, channels=("Y", "valid", "extra")), "channels"),
]


def outputs(url, bake_id) -> dict:
    with submitter(url) as c:
        return {o["path"]: o["sha256"] for o in c.get(f"/bakes/{bake_id}").json()["outputs"]}


def test_corrupt_uploads_are_refused_and_the_bake_completes_identical(start_farm, zone):
    farm = start_farm(max_attempts=10, blocklist_after=100)
    (bake,) = submit_zone(farm.url, zone, None, ("ao",))  # 5 jobs
    good = sim(farm.url, "good")  # online throughout: a refused job always has a worker that may take it
    for name, corrupt, check in CORRUPT:
        with sim(farm.url, f"bad-{name}") as w:  # a fresh worker: the one refused is kept off that job
            lease = w.lease(0)
            assert lease is not None, (name, {k: v for k, v in _bake(farm.url, bake["bake_id"]).items()
                                              if k in ("state", "message", "progress")})
            r = w.upload(lease, corrupt(lease.job))
            assert r.status_code == 422, (name, r.status_code, r.text)
            assert r.json()["check"] in (check if isinstance(check, tuple) else (check,)), (name, r.json())
            assert r.json()["detail"].startswith("invalid result: "), r.json()
    with good:
        assert good.run_until_idle(wait=0) == 5
    d = wait_bake(farm.url, bake["bake_id"])
    assert d["state"] == "done", d["message"]
    rejected = [a for a in d["attempts"] if a["outcome"] == "rejected"]
    assert len(rejected) == len(CORRUPT)
    assert any("truncated or corrupt" in a["message"] for a in rejected)
    # the same bake with only good uploads: the same bytes
    (clean,) = submit_zone(farm.url, zone, None, ("ao",), force=True)
    with sim(farm.url, "clean") as w:
        assert w.run_until_idle(wait=0) == 5
    assert wait_bake(farm.url, clean["bake_id"])["state"] == "done"
    assert outputs(farm.url, bake["bake_id"]) == outputs(farm.url, clean["bake_id"])
    assert outputs(farm.url, bake["bake_id"])


def test_assembly_meeting_a_corrupt_stored_tile_requeues_that_job(start_farm, zone):
    """A tile passed the upload check but its stored copy is damaged before assembly (disk
    rot): the assembler sends that job back to the queue; the bake finishes identical."""
    farm = start_farm()
    (bake,) = submit_zone(farm.url, zone, None, ("ao",))
    w2 = sim(farm.url, "w2")
    with sim(farm.url, "w") as w:
        first = w.lease(0)
        assert w.complete(first).status_code == 201
        sha = hashlib.sha256(result_exr(first.job)).hexdigest()
        blob = farm.state.store.path(sha)
        blob.write_bytes(blob.read_bytes()[:-40])  # damaged in the store
        baked = w.run_until_idle(wait=0)
        # the streaming assembly may meet the damaged tile while w still bakes the rest: then w
        # gets the requeued job too (5); otherwise it is queued after w went idle (4)
        assert baked in (4, 5)
    if baked == 4:  # assembly meets the damaged tile, the job is queued again
        wait_until(lambda: _job(farm.url, bake["bake_id"], first.job["job_id"])["state"] == "queued", 60,
                   "the damaged tile's job to be requeued")
    with w2:
        assert w2.run_until_idle(wait=0) == 5 - baked
    d = wait_bake(farm.url, bake["bake_id"])
    assert d["state"] == "done", d["message"]
    job = next(j for j in d["jobs_detail"] if j["job_id"] == first.job["job_id"])
    assert "assembly refused its result" in job["message"] and "corrupt" in job["message"]
    (clean,) = submit_zone(farm.url, zone, None, ("ao",), force=True)
    with sim(farm.url, "clean") as w:
        w.run_until_idle(wait=0)
    assert wait_bake(farm.url, clean["bake_id"])["state"] == "done"
    assert outputs(farm.url, bake["bake_id"]) == outputs(farm.url, clean["bake_id"])


def _bake(url, bake_id):
    with submitter(url) as c:
        return c.get(f"/bakes/{bake_id}").json()


def _job(url, bake_id, name):
    with submitter(url) as c:
        return next(j for j in c.get(f"/bakes/{bake_id}").json()["jobs_detail"] if j["job_id"] == name)


# --------------------------------------------------------------------------- row 5: bounded submissions


def _post_zone(url: str, zone_dir: Path, product="ao") -> httpx.Response:
    """Upload a zone's files and submit it, without the client's own validation (a client that
    skipped ``bakefarm validate``)."""
    files = sorted(p for p in zone_dir.rglob("*") if p.is_file())
    body = {"zone": zone_dir.name, "tod": None, "product": product, "quality": "preview", "source": "artist",
            "files": []}
    with submitter(url) as c:
        for p in files:
            data = p.read_bytes()
            sha = hashlib.sha256(data).hexdigest()
            assert c.put(f"/blobs/{sha}", content=data).status_code in (200, 201)
            body["files"].append({"path": p.relative_to(zone_dir).as_posix(), "sha256": sha})
        return c.post("/bakes", json=body)


def test_tile_size_one_at_512_is_refused_fast_naming_the_field(start_farm, tmp_path):
    farm = start_farm()
    z = make_zone(tmp_path / "zones", "huge", resolution=512, tile=8)
    toml = z / "zone.toml"
    toml.write_text(toml.read_text().replace("tile_size = 8", "tile_size = 1"))
    t0 = time.perf_counter()
    r = _post_zone(farm.url, z)
    print(f"tile_size 1 at 512: {r.status_code} after {time.perf_counter() - t0:.3f} s (uploads included)")
    assert r.status_code == 422, r.text
    p = r.json()
    assert p["field"] == "files[huge/zone.toml].bake.tile_size", p
    assert "smaller than 8" in p["detail"], p
    # a legal tile size that still makes too many jobs: the count, the limit and the way out
    toml.write_text(toml.read_text().replace("tile_size = 1", "tile_size = 8"))
    farm2 = start_farm(max_jobs_per_bake=1000)
    r = _post_zone(farm2.url, z)
    assert r.status_code == 422, r.text
    p = r.json()
    assert p["field"] == "files[huge/zone.toml].bake.tile_size", p
    assert "5,120 jobs" in p["detail"] and "1,000" in p["detail"] and "tile_size >= 32" in p["detail"], p
    with submitter(farm2.url) as c:
        assert c.get("/bakes").json() == []  # nothing was created


def test_a_big_allowed_submission_does_not_block_health(start_farm, tmp_path):
    """While the database inserts a bake's jobs, /health answers: the creation runs off the
    event loop.  The creation is held (on an event) until /health has answered."""
    farm = start_farm()
    z = make_zone(tmp_path / "zones", "wide", resolution=512, tile=8)  # 4096 + 1024 ao jobs
    farm_obj = farm.state.farm
    creating, health_answered = threading.Event(), threading.Event()
    original = farm_obj.create_bake

    def held_create_bake(**kw):
        creating.set()
        health_answered.wait(120)
        return original(**kw)

    farm_obj.create_bake = held_create_bake
    result = {}
    t = threading.Thread(target=lambda: result.setdefault("r", _post_zone(farm.url, z)))
    t.start()
    assert creating.wait(120), "the submission never reached create_bake"
    t0 = time.perf_counter()
    r = httpx.get(farm.url + "/api/v1/health", timeout=120)
    latency = time.perf_counter() - t0
    in_progress = not health_answered.is_set() and t.is_alive()
    health_answered.set()
    t.join(120)
    print(f"/health latency while create_bake was in progress: {latency * 1000:.1f} ms")
    assert r.status_code == 200 and in_progress
    assert result["r"].status_code == 201, result["r"].text
    assert result["r"].json()["jobs"] == 4096 + 1024


# --------------------------------------------------------------------------- row 6: streamed blobs


def _rss(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS")


def test_a_large_blob_streams_to_disk_not_memory(start_farm):
    """512 MiB streamed: the server's resident memory grows by far less than the body; a wrong
    hash stores nothing; Content-Length over the limit is refused before the body is read."""
    size, block = 512 << 20, 1 << 20
    farm = start_farm(max_blob_bytes=1 << 30)
    pattern = np.random.default_rng(3).bytes(block)
    h = hashlib.sha256()
    for _ in range(size // block):
        h.update(pattern)
    sha = h.hexdigest()
    peak = {"rss": 0}
    stop = threading.Event()

    def watch():
        while not stop.is_set():
            peak["rss"] = max(peak["rss"], _rss(os.getpid()))
            stop.wait(0.01)

    def body():
        for _ in range(size // block):
            yield pattern

    base = _rss(os.getpid())
    watcher = threading.Thread(target=watch)
    watcher.start()
    try:
        with submitter(farm.url) as c:
            r = c.put(f"/blobs/{sha}", content=body(), timeout=300)
    finally:
        stop.set()
        watcher.join()
    growth = peak["rss"] - base
    print(f"server RSS growth while 512 MiB streamed in: {growth / 2**20:.1f} MiB")
    assert r.status_code == 201, r.text
    assert r.json() == {"sha256": sha, "size": size}
    assert growth < 64 << 20
    assert farm.state.store.size(sha) == size
    assert list((farm.state.store.root / "tmp").iterdir()) == []
    # a wrong hash: 422 and nothing stored, no temporary file left
    other = "0" * 64
    with submitter(farm.url) as c:
        r = c.put(f"/blobs/{other}", content=(pattern for _ in range(8)))
    assert r.status_code == 422 and "hashes to" in r.json()["detail"]
    assert not farm.state.store.has(other) and list((farm.state.store.root / "tmp").iterdir()) == []


def test_blob_over_the_limit_is_413(start_farm):
    farm = start_farm(max_blob_bytes=1 << 20)
    data = b"x" * ((1 << 20) + 1)
    sha = hashlib.sha256(data).hexdigest()
    with submitter(farm.url) as c:
        r = c.put(f"/blobs/{sha}", content=data)  # Content-Length says it: refused at once
        assert r.status_code == 413 and "Content-Length" in r.json()["detail"], r.text

        def chunks():  # no Content-Length (chunked): refused once the limit is passed
            for i in range(0, len(data), 65536):
                yield data[i:i + 65536]

        r = c.put(f"/blobs/{sha}", content=chunks())
        assert r.status_code == 413 and "limit" in r.json()["detail"], r.text
    assert not farm.state.store.has(sha)
