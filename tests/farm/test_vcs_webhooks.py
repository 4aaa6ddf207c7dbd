"""The webhook door of the real scheduler (uvicorn in a thread, SQLite and PostgreSQL):
bodies are never held before they are checked, and a replayed signed delivery fetches once.

The remote is a real bare git repository with nothing to bake, so every fetch the watcher
makes is visible as its ``fetches`` counter and every trigger as a ``vcs_trigger`` event.
Memory is the peak resident set of this process (the server runs in it), measured from
``/proc/self/status`` ``VmHWM`` after resetting the peak (``/proc/self/clear_refs``).
"""

from __future__ import annotations

import json
import select
import socket
import sys
from pathlib import Path

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scheduler" / "tests"))

import vcskit  # noqa: E402
from farmkit import ThreadServer, make_settings, wait_until  # noqa: E402

SECRET = "gh-secret-123"
MiB = 1 << 20
HUGE = 400 * MiB  # what the issue sent


class HookServer:
    def __init__(self, tmp: Path, db_url: str):
        from bakefarm.vcs.config import VcsConfig

        self.tmp = tmp
        self.remote, self.work = vcskit.make_remote(tmp, zones=())
        self.vcs = VcsConfig.for_data_dir(tmp / "farm", "file://" + str(self.remote), author_name=vcskit.FARM_NAME,
                                          author_email=vcskit.FARM_EMAIL, poll_interval_s=3600, github_secret=SECRET,
                                          gitea_secret="gitea-secret", gitlab_token="gl-token")
        self.settings = make_settings(tmp, db_url)
        self.start()

    def start(self):
        self.server = ThreadServer(self.settings, self.vcs)
        self.port = int(self.server.url.rsplit(":", 1)[1])
        wait_until(lambda: self.status()["fetches"] >= 1, 60, "the watcher's first fetch")

    def stop(self):
        self.server.stop()

    def status(self) -> dict:
        return httpx.get(self.server.url + "/api/v1/vcs/status", timeout=60).json()

    def body(self) -> bytes:
        return json.dumps({"ref": "refs/heads/main", "after": vcskit.git(self.remote, "rev-parse", "main"),
                           "repository": {"full_name": "studio/assets",
                                          "clone_url": "file://" + str(self.remote)}}).encode()

    def github(self, body: bytes, delivery: str | None) -> httpx.Response:
        from bakefarm.vcs.webhooks import sign_github

        h = {"X-GitHub-Event": "push", "Content-Type": "application/json",
             "X-Hub-Signature-256": sign_github(SECRET, body)}
        if delivery:
            h["X-GitHub-Delivery"] = delivery
        return httpx.post(self.server.url + "/api/v1/vcs/webhook", content=body, headers=h, timeout=60)

    def triggers(self) -> int:
        return sum(1 for e in self.status()["events"] if e["event"] == "vcs_trigger")


@pytest.fixture
def hooks(tmp_path, db_url):
    h = HookServer(tmp_path, db_url)
    yield h
    h.stop()


# --------------------------------------------------------------------------- body limits


def _peak_rss_reset() -> None:
    Path("/proc/self/clear_refs").write_text("5")


def _kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise AssertionError(f"/proc/self/status has no {field}")


def _send_huge(port: int, head: str, total: int, chunked: bool) -> tuple[int, int]:
    """Send a request of ``total`` body bytes as fast as the server takes them; (status, bytes sent).

    Stops sending as soon as the server answers (or closes); the deadline only bounds a hang.
    """
    s = socket.create_connection(("127.0.0.1", port))
    s.sendall(head.encode("latin-1"))
    piece = b"x" * MiB
    frame = (b"%x\r\n" % len(piece)) + piece + b"\r\n" if chunked else piece
    sent = offset = 0
    s.setblocking(False)
    try:
        while sent < total:
            readable, writable, _ = select.select([s], [s], [], 120)
            if readable:
                break  # the server has answered (or closed) before taking the whole body
            assert writable, "neither answered nor read the body within 120 s"
            try:
                n = s.send(frame[offset:])
            except (BrokenPipeError, ConnectionResetError):
                break
            offset += n
            if offset == len(frame):
                offset = 0
                sent += len(piece)
        else:
            if chunked:
                s.setblocking(True)
                s.sendall(b"0\r\n\r\n")
        s.setblocking(True)
        s.settimeout(120)
        data = b""
        while b"\r\n" not in data:
            got = s.recv(4096)
            if not got:
                break
            data += got
    finally:
        s.close()
    assert data.startswith(b"HTTP/1.1 "), f"no HTTP answer: {data[:200]!r}"
    return int(data.split()[1]), sent


def _head(headers: dict[str, str]) -> str:
    return "POST /api/v1/vcs/webhook HTTP/1.1\r\nHost: 127.0.0.1\r\n" + \
        "".join(f"{k}: {v}\r\n" for k, v in headers.items()) + "\r\n"


BODY_CASES = [
    # (what, headers, chunked, expected status, allowed peak growth in MiB)
    ("unsigned, Content-Length 400 MiB", {"X-GitHub-Event": "push", "Content-Length": str(HUGE)}, False, 413, 8),
    ("unsigned, streamed 400 MiB", {"X-GitHub-Event": "push", "Transfer-Encoding": "chunked"}, True, 401, 8),
    ("unknown sender, streamed", {"Transfer-Encoding": "chunked"}, True, 401, 8),
    ("GitLab with a wrong token, streamed", {"X-Gitlab-Event": "Push Hook", "X-Gitlab-Token": "nope",
                                             "Transfer-Encoding": "chunked"}, True, 401, 8),
    # a signature header can only be checked against the body: read up to the limit (25 MiB).  The
    # bytearray's growth and its copy hold about twice that at the peak, and on a loaded machine the
    # transport's buffers more (66 MiB seen): the bound says "the limit, not the 400 MiB" (the old
    # code grew by 803 MiB)
    ("signed-looking, streamed 400 MiB", {"X-GitHub-Event": "push", "X-Hub-Signature-256": "sha256=" + "0" * 64,
                                          "Transfer-Encoding": "chunked"}, True, 413, 128),
]


@pytest.mark.parametrize("what,headers,chunked,status,growth_mib", BODY_CASES, ids=[c[0] for c in BODY_CASES])
def test_large_bodies_are_refused_before_they_are_held(hooks, what, headers, chunked, status, growth_mib, capsys):
    fetches = hooks.status()["fetches"]
    rss0 = _kib("VmRSS")
    _peak_rss_reset()
    got, sent = _send_huge(hooks.port, _head(headers), HUGE, chunked)
    grew_mib = (_kib("VmHWM") - rss0) / 1024
    with capsys.disabled():
        print(f"\n[webhook body] {what}: {got} after {sent / MiB:.0f} MiB sent, peak RSS +{grew_mib:.1f} MiB")
    assert got == status, what
    assert sent < HUGE, f"{what}: the server read the whole {HUGE >> 20} MiB body before answering"
    assert grew_mib < growth_mib, f"{what}: the server grew by {grew_mib:.1f} MiB"
    # the server is fine and fetched nothing
    assert hooks.status()["fetches"] == fetches


# --------------------------------------------------------------------------- replays


def test_a_replayed_signed_delivery_fetches_once_even_after_a_restart(hooks):
    body = hooks.body()
    f0, t0 = hooks.status()["fetches"], hooks.triggers()
    r = hooks.github(body, "delivery-1")
    assert r.status_code == 200 and r.json()["triggered"], r.text
    wait_until(lambda: hooks.status()["fetches"] == f0 + 1, 60, "the fetch of the first delivery")
    replies = [hooks.github(body, "delivery-1") for _ in range(50)]
    assert {(x.status_code, x.json()["triggered"]) for x in replies} == {(200, False)}
    assert all(x.json()["ignored"] == "duplicate delivery delivery-1" for x in replies)
    # another delivery is a fetch: once it is done, every earlier trigger has been handled
    assert hooks.github(body, "delivery-2").json()["triggered"]
    wait_until(lambda: hooks.status()["fetches"] >= f0 + 2, 60, "the fetch of the second delivery")
    assert hooks.status()["fetches"] == f0 + 2, "50 replays of one delivery: no fetch"
    assert hooks.triggers() - t0 == 2
    state = json.loads(Path(hooks.vcs.state_path).read_text())
    assert {"github:delivery-1", "github:delivery-2"} <= set(state["deliveries"])
    # a restart remembers the ids: a replay now still fetches nothing
    hooks.stop()
    hooks.start()
    f1 = hooks.status()["fetches"]
    for _ in range(5):
        r = hooks.github(body, "delivery-1")
        assert r.status_code == 200 and r.json()["ignored"] == "duplicate delivery delivery-1", r.text
    assert hooks.github(body, "delivery-3").json()["triggered"]
    wait_until(lambda: hooks.status()["fetches"] >= f1 + 1, 60, "the fetch of the third delivery")
    assert hooks.status()["fetches"] == f1 + 1
    # a hook without a delivery id cannot be told from a replay: it triggers, as before
    assert hooks.github(body, None).json()["triggered"]
