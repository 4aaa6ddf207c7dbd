"""The event stream (``GET /api/v1/events``, Server-Sent Events; services/bakefarm_service/events.py):
a real uvicorn farm with a real C++ worker, a client reading the stream as the dashboard does
(Authorization header, no token in the URL); who may read it; and the hub's promises (a slow
client is dropped, never waited for; heartbeat comments; Last-Event-ID replay).  Every wait is
generous and nothing is timed: the 2 s figure of docs/dashboard.md is a measurement."""

from __future__ import annotations

import asyncio
import io
import json
import os
import queue
import subprocess
import threading
from pathlib import Path

import httpx
import pytest
from farmkit import SUBMIT_TOKEN, WORKER_TOKEN, submit_zone, wait_bake, wait_until

VIEWER_TOKEN = "viewer-secret-89ab"
REPO = Path(__file__).resolve().parents[2]


class StreamReader:
    """Reads the stream in a thread: every message as (event, data) in ``messages``."""

    def __init__(self, url: str, token: str):
        self.messages: queue.Queue = queue.Queue()
        self.stop = threading.Event()
        self.status: int | None = None
        self.opened = threading.Event()
        self.response: httpx.Response | None = None
        self.thread = threading.Thread(target=self._run, args=(url, token), daemon=True)
        self.thread.start()
        assert self.opened.wait(60), "the stream did not open"

    def _run(self, url, token):
        timeout = httpx.Timeout(60.0, read=120.0)
        try:
            with httpx.stream("GET", url + "/api/v1/events", headers={"Authorization": f"Bearer {token}"},
                              timeout=timeout) as r:
                self.response = r
                self.status = r.status_code
                self.content_type = r.headers.get("content-type", "")
                self.opened.set()
                event, data = None, []
                for line in r.iter_lines():
                    if self.stop.is_set():
                        return
                    if line == "":
                        if data:
                            self.messages.put((event, json.loads("\n".join(data))))
                        event, data = None, []
                    elif line.startswith(":"):
                        self.messages.put((":", line))
                    elif line.startswith("event: "):
                        event = line[len("event: "):]
                    elif line.startswith("data: "):
                        data.append(line[len("data: "):])
        except Exception:  # noqa: BLE001 - closed from the test thread, or the server went away
            pass
        finally:
            self.opened.set()
            self.messages.put((None, None))  # the stream ended

    def close(self):
        self.stop.set()
        if self.response is not None:
            try:
                self.response.close()
            except Exception:  # noqa: BLE001 - the reader thread may be closing it too
                pass
        self.thread.join(timeout=60)

    def until(self, pred, timeout: float = 120.0, what: str = "an event"):
        seen = []
        while True:
            try:
                event, data = self.messages.get(timeout=timeout)
            except queue.Empty:
                raise AssertionError(f"no {what} within {timeout} s; seen: {seen[-20:]}") from None
            if event is None:
                raise AssertionError(f"the stream ended before {what}; seen: {seen[-20:]}")
            seen.append(event)
            if event != ":" and pred(event, data):
                return data


def test_a_job_finishing_by_a_real_worker_appears_on_the_stream(start_farm, zone, worker, tmp_path, monkeypatch):
    monkeypatch.setenv("BAKEFARM_HISTORY_INTERVAL_S", "0.5")  # the farm's history: a sample every 0.5 s
    farm = start_farm(viewer_token=VIEWER_TOKEN)
    farm.app.state.events.heartbeat_s = 0.5
    reader = StreamReader(farm.url, VIEWER_TOKEN)
    try:
        assert reader.status == 200 and reader.content_type.startswith("text/event-stream")
        hello = reader.until(lambda e, d: e == "hello", what="hello")
        assert hello["kind"] == "hello" and isinstance(hello["seq"], int)
        (bake,) = submit_zone(farm.url, zone, None, ("height",))
        bid = bake["bake_id"]
        created = reader.until(lambda e, d: e == "bake_created" and d["bake_id"] == bid, what="bake_created")
        assert created["jobs"] == 4 and created["zone"] == "plaza"
        follower = Follower(farm.url, bid)
        wait_until(lambda: farm.app.state.events.clients >= 2, timeout=120, what="status --follow connected")
        env = {**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN}
        log = open(tmp_path / "worker.log", "ab")
        proc = subprocess.Popen([str(worker), "run", "--server", farm.url, "--name", "w-events", "--cache",
                                 str(tmp_path / "cache"), "--threads", "1", "--wait", "2", "--backoff-max", "2"],
                                env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            done = reader.until(lambda e, d: e == "done" and d["bake_id"] == bid, what="a job done")
            assert done["job_id"].startswith("plaza-") and "-height-L0" in done["job_id"] and done["worker_id"]
            assert "lease_id" not in done and "job" not in done  # internal ids stay inside
            reader.until(lambda e, d: e == "bake_done" and d["bake_id"] == bid, what="bake_done")
            assert wait_bake(farm.url, bid, timeout=120)["state"] == "done"
            _check_history_preview_and_geometry(farm.url, bid, zone)
            # bakefarm status --follow printed the same transitions live, one line each
            lines = follower.until("bake_done")
            assert sum(" done " in f" {x} " for x in lines) == 4 and all(f"bake {bid[:8]}" in x for x in lines), lines
            assert any("worker w-events" in x and " done " in f" {x} " for x in lines), lines
            assert follower.stop() == 0
        finally:
            proc.terminate()
            proc.wait(timeout=60)
            log.close()
        reader.until(lambda e, d: e == "worker_signed_off", what="the worker's sign-off")
        # the keep-alive comment arrives while nothing happens
        while True:
            event, _ = reader.messages.get(timeout=60)
            assert event is not None, "the stream ended"
            if event == ":":
                break
    finally:
        reader.close()
    text = (tmp_path / "worker.log").read_text(errors="replace")
    assert VIEWER_TOKEN not in text


class Follower:
    """``bakefarm status --follow --bake ID`` in a subprocess (the viewer token from the environment)."""

    def __init__(self, url: str, bake_id: str):
        import sys

        exe = Path(sys.executable).parent / "bakefarm"
        self.proc = subprocess.Popen([str(exe), "status", "--follow", "--server", url, "--bake", bake_id],
                                     env={**os.environ, "BAKEFARM_VIEWER_TOKEN": VIEWER_TOKEN}, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.lines: queue.Queue = queue.Queue()
        threading.Thread(target=lambda: [self.lines.put(x.rstrip("\n")) for x in self.proc.stdout] and None,
                         daemon=True).start()

    def until(self, word: str, timeout: float = 120.0) -> list[str]:
        seen = []
        while True:
            try:
                line = self.lines.get(timeout=timeout)
            except queue.Empty:
                raise AssertionError(f"status --follow printed no {word} within {timeout} s: {seen}") from None
            seen.append(line)
            if f" {word} " in f" {line} ":
                return seen

    def stop(self) -> int:
        self.proc.terminate()  # SIGTERM ends it as Ctrl-C does
        try:
            return self.proc.wait(timeout=60)
        finally:
            self.proc.stdout.close()
            self.proc.stderr.close()


def test_status_follow_names_the_token_it_was_refused(start_farm, zone):
    import sys

    farm = start_farm(viewer_token=VIEWER_TOKEN)
    exe = Path(sys.executable).parent / "bakefarm"
    out = subprocess.run([str(exe), "status", "--follow", "--server", farm.url, "--token", "wrong-token-123"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "--token" in out.stderr and "401" in out.stderr, out.stderr
    env = {k: v for k, v in os.environ.items() if k not in ("BAKEFARM_VIEWER_TOKEN", "BAKEFARM_SUBMIT_TOKEN",
                                                              "BAKEFARM_ARTIST_TOKEN")}
    out = subprocess.run([str(exe), "status", "--follow", "--server", farm.url], capture_output=True, text=True,
                         timeout=120, env=env)
    assert out.returncode != 0 and "BAKEFARM_VIEWER_TOKEN" in out.stderr, out.stderr
    # the submit token reads the stream too; --json prints each event as one JSON line; --count ends it
    env["BAKEFARM_SUBMIT_TOKEN"] = SUBMIT_TOKEN
    p = subprocess.Popen([str(exe), "status", "--follow", "--json", "--count", "1", "--server", farm.url], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: farm.app.state.events.clients >= 1, timeout=120, what="status --follow connected")
        (bake,) = submit_zone(farm.url, zone, None, ("height",))
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=60)
    assert p.returncode == 0, err
    (line,) = out.splitlines()
    d = json.loads(line)
    assert d["kind"] == "bake_created" and d["bake_id"] == bake["bake_id"] and d["jobs"] == 4


def _check_history_preview_and_geometry(url: str, bid: str, zone: Path) -> None:
    """The dashboard's other reads, on the bake the real worker just did."""
    import hashlib

    import numpy as np
    from PIL import Image

    auth = {"Authorization": f"Bearer {VIEWER_TOKEN}"}
    # the farm's last hour: the sampler counted the 4 jobs done (from the event hub's counters)
    assert httpx.get(url + "/api/v1/farm/history", timeout=60).status_code == 401
    hist = wait_until(lambda: (h := httpx.get(url + "/api/v1/farm/history", headers=auth, timeout=60).json())
                      and sum(h["done"]) >= 4 and h, timeout=120, what="the 4 jobs in the history")
    n = len(hist["t"])
    assert n >= 2 and all(len(hist[k]) == n for k in ("queued", "leased", "workers_online", "done", "failed"))
    assert hist["interval_s"] == 0.5 and hist["t"] == sorted(hist["t"]) and sum(hist["done"]) == 4
    assert hist["queued"][-1] == 0 and hist["leased"][-1] == 0 and max(w or 0 for w in hist["workers_online"]) == 1
    # each level's picture from the landed tiles: the 4 height tiles of level 0, all landed
    r = httpx.get(f"{url}/api/v1/bakes/{bid}/levels/0/preview", headers=auth, timeout=60)
    assert r.status_code == 200 and r.headers["content-type"] == "image/png", r.text
    assert r.headers["x-bakefarm-jobs-landed"] == "4/4"
    a = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGBA"))
    assert a.shape[0] == a.shape[1] >= 2 and (a[:, :, 3] == 255).all() and a[:, :, :3].std() > 0
    assert httpx.get(f"{url}/api/v1/bakes/{bid}/levels/9/preview", headers=auth, timeout=60).status_code == 404
    # the zone's geometry as the bake baked it, each file in the blob store
    g = httpx.get(f"{url}/api/v1/bakes/{bid}/geometry", headers=auth, timeout=60).json()
    assert g["zone"] == "plaza" and [m["path"] for m in g["meshes"]] == ["geometry/city.glb"], g
    blob = httpx.get(f"{url}/api/v1/blobs/{g['meshes'][0]['sha256']}", headers=auth, timeout=60)
    assert blob.status_code == 200 and hashlib.sha256(blob.content).hexdigest() == g["meshes"][0]["sha256"]
    assert blob.content == (zone / "geometry" / "city.glb").read_bytes()


def test_the_stream_needs_a_read_credential_and_never_the_registration_secret(start_farm):
    farm = start_farm(viewer_token=VIEWER_TOKEN)
    farm.app.state.events.heartbeat_s = 0.5  # the readers notice their close at the next keep-alive
    url = farm.url + "/api/v1/events"
    assert httpx.get(url, timeout=60).status_code == 401
    r = httpx.get(url, headers={"Authorization": "Bearer not-a-token-at-all"}, timeout=60)
    assert r.status_code == 401 and r.headers["content-type"] == "application/problem+json"
    r = httpx.get(url, headers={"Authorization": f"Bearer {WORKER_TOKEN}"}, timeout=60)
    assert r.status_code == 403 and "registration" in r.json()["detail"]
    # the viewer token only reads: a write is refused as the wrong kind of credential
    r = httpx.post(farm.url + "/api/v1/bakes/" + "a" * 32 + "/cancel",
                   headers={"Authorization": f"Bearer {VIEWER_TOKEN}"}, timeout=60)
    assert r.status_code == 403 and "viewer" in r.json()["detail"], r.text
    for token in (VIEWER_TOKEN, SUBMIT_TOKEN):
        reader = StreamReader(farm.url, token)
        try:
            assert reader.status == 200
            reader.until(lambda e, d: e == "hello", what="hello")
        finally:
            reader.close()


def test_the_viewer_token_is_checked_like_the_others(tmp_path):
    from farmkit import make_settings
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="at least 8"):
        make_settings(tmp_path, "sqlite://", viewer_token="short")
    with pytest.raises(ValidationError, match="viewer_token must differ"):
        make_settings(tmp_path, "sqlite://", viewer_token=SUBMIT_TOKEN)
    assert make_settings(tmp_path, "sqlite://").viewer_token is None


# ---------------------------------------------------------------------- the hub, without a server


def _run(coro):
    return asyncio.run(asyncio.wait_for(coro, 120))


def test_a_slow_client_is_dropped_and_the_publisher_never_waits():
    from bakefarm_service.events import EventHub

    async def main():
        hub = EventHub(asyncio.get_running_loop(), ring=10, coalesce_s=0.001)
        slow, fast = hub.subscribe(), hub.subscribe()
        slow_stream, fast_stream = hub.stream(slow), hub.stream(fast)
        assert b"event: hello" in await anext(fast_stream)
        assert b"event: hello" in await anext(slow_stream)
        for i in range(25):
            hub.publish("done", {"job_id": f"j{i}", "job": 7, "lease_id": "x"})
            await asyncio.sleep(0)  # the hand-off runs on the loop
            if i % 5 == 4:  # the fast client keeps up (the ticker wakes it)
                chunk = await anext(fast_stream)
                assert chunk.count(b"event: done") == 5 and b"lease_id" not in chunk and b'"job"' not in chunk
        assert hub.seq == 25 and hub.clients == 2
        # the slow one fell 25 messages behind a ring of 10: its stream ends at its next read
        assert [c async for c in slow_stream] == []
        assert slow.dropped and hub.dropped_total == 1 and hub.clients == 1 and not fast.dropped
        await fast_stream.aclose()
        assert hub.clients == 0
        # a request that ends before its response starts leaves no client behind
        never = hub.open_stream()
        assert hub.clients == 0
        assert b"hello" in await anext(never) and hub.clients == 1
        await never.aclose()
        assert hub.clients == 0

    _run(main())


def test_batches_keep_alive_comments_replay_after_last_event_id_and_close():
    from bakefarm_service.events import EventHub

    async def main():
        hub = EventHub(asyncio.get_running_loop(), heartbeat_s=0.05, coalesce_s=0.01)
        for i in range(5):
            hub.publish("leased", {"job_id": f"j{i}"})
        await asyncio.sleep(0)
        c = hub.subscribe(last_event_id=3)
        s = hub.stream(c)
        assert b"retry:" in await anext(s)
        replay = await anext(s)  # one write for both
        assert replay.count(b"event: leased") == 2 and b"id: 4\n" in replay and b"id: 5\n" in replay
        assert await anext(s) == b": keep-alive\n\n"
        for i in range(3):
            hub.publish("done", {"job_id": f"j{i}"})
        await asyncio.sleep(0)
        assert (await anext(s)).count(b"event: done") == 3
        hub.close()
        assert [x async for x in s] == []
        late = hub.subscribe(last_event_id=0)  # older than the ring holds: from what it still has
        assert late.cursor == 0

    _run(main())
