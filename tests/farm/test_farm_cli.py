"""The farm's CLI: serve's settings validation, submit, status (--json and the table)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
from pathlib import Path

import httpx
import pytest
from farmkit import BAKEFARM, SUBMIT_TOKEN, WORKER_TOKEN, wait_until

from bakefarm_tools.farm_sim import SimulatedWorker


def bakefarm(*args, env=None, timeout=120):
    return subprocess.run([BAKEFARM, *args], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **(env or {})})


def test_serve_refuses_bad_settings(tmp_path):
    r = bakefarm("serve", "--data", str(tmp_path), "--worker-token", "short", "--submit-token", "long-enough-1")
    assert r.returncode == 2 and "worker_token" in r.stderr and "at least 8" in r.stderr
    r = bakefarm("serve", "--data", str(tmp_path), "--worker-token", "same-token-1", "--submit-token", "same-token-1")
    assert r.returncode == 2 and "must differ" in r.stderr
    r = bakefarm("serve", "--data", str(tmp_path), "--worker-token", "tok-aaaaaaa", "--submit-token", "tok-bbbbbbbb",
                 "--lease-seconds", "-1")
    assert r.returncode == 2 and "lease_seconds" in r.stderr
    env = {k: v for k, v in os.environ.items() if not k.startswith("BAKEFARM_")}
    r = subprocess.run([BAKEFARM, "serve", "--data", str(tmp_path)], capture_output=True,
                       text=True, env=env, timeout=60)
    assert r.returncode == 2 and "worker_token" in r.stderr and "submit_token" in r.stderr


def test_submit_wait_out_and_status(farm, zone, tmp_path):
    env = {"BAKEFARM_SERVER": farm.url, "BAKEFARM_SUBMIT_TOKEN": SUBMIT_TOKEN}
    r = bakefarm("submit", str(zone), "--products", "height", env={"BAKEFARM_SERVER": farm.url,
                                                                   "BAKEFARM_SUBMIT_TOKEN": ""})
    assert r.returncode == 2 and "token" in r.stderr
    r = bakefarm("submit", str(zone), "--products", "irradiance", env=env)
    assert r.returncode == 2 and "--tod" in r.stderr
    stop = threading.Event()

    def work():
        with SimulatedWorker(farm.url, WORKER_TOKEN, "sim") as w:
            w.register()
            while not stop.is_set():
                w.run_until_idle(wait=0.2)

    t = threading.Thread(target=work, daemon=True)
    t.start()
    try:
        r = bakefarm("submit", str(zone), "--tod", "noon", "--out", str(tmp_path / "got"), "--json", env=env)
        assert r.returncode == 0, r.stderr
        rows = json.loads(r.stdout)
        assert [b["product"] for b in rows] == ["irradiance", "ao", "height"]
        assert all(b["state"] == "done" for b in rows)
        assert (tmp_path / "got" / "irradiance" / "slices" / "irradiance_L0.exr").is_file()
        assert (tmp_path / "got" / "height" / "manifest.json").is_file()
    finally:
        stop.set()
        t.join(timeout=10)
    r = bakefarm("status", "--json", env=env)
    assert r.returncode == 0
    snap = json.loads(r.stdout)
    assert len(snap["bakes"]) == 3 and snap["workers"][0]["name"] == "sim"
    r = bakefarm("status", "--once", env=env)
    assert r.returncode == 0 and "irradiance" in r.stdout and "100%" in r.stdout
    r = bakefarm("status", "--bake", rows[0]["bake_id"], "--once", env=env)
    assert r.returncode == 0 and "plaza-noon-irradiance-L0-T0_0" in r.stdout
    r = bakefarm("cancel", rows[0]["bake_id"], env=env)
    assert r.returncode == 1 and "already done" in r.stderr


def _children(pid: int) -> list[int]:
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += [int(k) for k in (task / "children").read_text().split()]
    return kids


def _cmdline(pid: int) -> bytes:
    return Path(f"/proc/{pid}/cmdline").read_bytes()


@pytest.mark.parametrize("how", ["env", "file", "flag"])
def test_worker_command_keeps_the_token_out_of_the_children_s_command_lines(farm, tmp_path, how):
    """`bakefarm worker` hands the token to each bakefarm-worker in its environment (readable by
    this user only), never in argv: /proc/PID/cmdline is world-readable."""
    env = {k: v for k, v in os.environ.items() if k != "BAKEFARM_WORKER_TOKEN"}
    args = [BAKEFARM, "worker", "--count", "1", "--server", farm.url]
    if how == "env":
        env["BAKEFARM_WORKER_TOKEN"] = WORKER_TOKEN
    elif how == "file":
        token_file = tmp_path / "worker.token"
        token_file.touch(mode=0o600)
        token_file.write_text(WORKER_TOKEN + "\n")
        args += ["--token-file", str(token_file)]
    else:
        args += ["--token", WORKER_TOKEN]
    log = open(tmp_path / "worker.log", "wb")
    parent = subprocess.Popen([*args, "--", "--wait", "1", "--cache", str(tmp_path / "cache")],
                              stdout=log, stderr=subprocess.STDOUT, env=env)
    try:
        online = wait_until(lambda: [w for w in httpx.get(farm.url + "/api/v1/workers").json() if w["online"]],
                            60, "the worker to register")
        assert len(online) == 1  # registered with the token it was given
        children = _children(parent.pid)
        assert len(children) == 1
        child = children[0]
        assert b"bakefarm-worker" in _cmdline(child)
        assert WORKER_TOKEN.encode() not in _cmdline(child)
        assert b"--token" not in _cmdline(child).split(b"\0")
        child_env = Path(f"/proc/{child}/environ").read_bytes().split(b"\0")
        assert f"BAKEFARM_WORKER_TOKEN={WORKER_TOKEN}".encode() in child_env
        if how != "flag":  # with --token the parent's own argv has it: the warning says so
            assert WORKER_TOKEN.encode() not in _cmdline(parent.pid)
        # the children run 10 steps nicer than the command (the default --nice)
        assert os.getpriority(os.PRIO_PROCESS, child) == min(19, os.getpriority(os.PRIO_PROCESS, parent.pid) + 10)
        parent.send_signal(signal.SIGTERM)
        assert parent.wait(60) == 0
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        log.close()
    out = (tmp_path / "worker.log").read_text()
    assert WORKER_TOKEN not in out  # neither the CLI nor the worker's log lines print it
    assert ("--token puts the worker token in the process list" in out) == (how == "flag")
