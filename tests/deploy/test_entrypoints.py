"""The images' commands run here, outside a container: the worker image's entrypoint starts the
real worker against a real scheduler (`bakefarm serve`, SQLite) with the server and token from
the environment only, and both images' HEALTHCHECK commands, taken from the Dockerfiles as
written, pass while the scheduler answers and fail once it is gone."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from deploykit import DEPLOY, run

WORKER_TOKEN, SUBMIT_TOKEN = "entrypoint-worker-token", "entrypoint-submit-token"
BAKEFARM = str(Path(sys.executable).parent / "bakefarm")


def healthcheck(dockerfile: Path) -> list[str]:
    """The exec-form CMD of the Dockerfile's HEALTHCHECK."""
    text = re.sub(r"\\\n", " ", dockerfile.read_text())
    m = re.search(r"^HEALTHCHECK .*?CMD (\[.*\])\s*$", text, re.M)
    assert m, f"{dockerfile}: no exec-form HEALTHCHECK CMD"
    return json.loads(m.group(1))


@pytest.fixture
def scheduler(tmp_path):
    ready = tmp_path / "ready"
    log = open(tmp_path / "serve.log", "wb")
    proc = subprocess.Popen(
        [
            BAKEFARM,
            "serve",
            "--port",
            "0",
            "--data",
            str(tmp_path / "farm"),
            "--worker-token",
            WORKER_TOKEN,
            "--submit-token",
            SUBMIT_TOKEN,
            "--log-level",
            "WARNING",
            "--ready-file",
            str(ready),
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"bakefarm serve did not start: {(tmp_path / 'serve.log').read_text()[-2000:]}")
        time.sleep(0.05)
    yield proc, ready.read_text().strip()
    if proc.poll() is None:
        proc.terminate()
        proc.wait(20)
    log.close()


def test_the_worker_entrypoint_and_both_health_checks(tmp_path, scheduler, worker):
    proc, url = scheduler
    port = url.rsplit(":", 1)[1]
    sched_check = [
        a.replace("127.0.0.1:8600", f"127.0.0.1:{port}") for a in healthcheck(DEPLOY / "scheduler/Dockerfile")
    ]
    worker_check = healthcheck(DEPLOY / "worker/Dockerfile")
    env = {**os.environ, "BAKEFARM_SERVER": url}
    assert run(sched_check).returncode == 0
    assert run(worker_check, env=env).returncode == 0

    # the entrypoint as the image has it, with the binary and cache where they are here
    entry = tmp_path / "entrypoint.sh"
    cache = tmp_path / "cache"
    entry.write_text(
        (DEPLOY / "worker/entrypoint.sh")
        .read_text()
        .replace("/usr/local/bin/bakefarm-worker", str(worker))
        .replace("/var/cache/bakefarm-worker", str(cache))
    )
    entry.chmod(0o755)
    missing = run([str(entry)], env={k: v for k, v in os.environ.items() if k != "BAKEFARM_SERVER"})
    assert missing.returncode != 0 and "set BAKEFARM_SERVER" in missing.stderr

    w = subprocess.Popen(
        [str(entry), "--threads", "1", "--name", "entrypoint-test", "--wait", "2"],
        env={**env, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 30
        names = []
        while "entrypoint-test" not in names:
            assert w.poll() is None, w.stderr.read().decode()
            assert time.monotonic() < deadline, "the worker never registered"
            time.sleep(0.1)
            r = httpx.get(f"{url}/api/v1/workers", headers={"Authorization": f"Bearer {SUBMIT_TOKEN}"})
            names = [x["name"] for x in r.json()] if r.status_code == 200 else []
        # exec'd: the entrypoint's process is the worker, and the token is on no command line
        cmdline = Path(f"/proc/{w.pid}/cmdline").read_bytes().split(b"\0")
        assert Path(cmdline[0].decode()).name == "bakefarm-worker" and WORKER_TOKEN.encode() not in b" ".join(cmdline)
        w.send_signal(signal.SIGTERM)
        assert w.wait(30) == 0  # signed off cleanly
    finally:
        if w.poll() is None:
            w.kill()
            w.wait()

    proc.terminate()
    proc.wait(20)
    assert run(sched_check).returncode != 0
    assert run(worker_check, env=env).returncode != 0
