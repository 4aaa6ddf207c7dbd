"""Hosts with their own addresses for the farm tests: Linux network namespaces joined by veth
pairs to a bridge that lives in a namespace of its own (the machine's own network is touched
only by one veth into that bridge, for the test process itself).

    with Network() as net:                        # 10.231.<k>.0/24, k from the test's pid
        db = net.host("db")                       # 10.231.<k>.2
        db.run(["ip", "addr"])                    # a command inside the host
        net.cut(db) / net.mend(db)                # its cable pulled (link down) and plugged back

Everything is removed on exit, on failure too: the processes started inside the namespaces
(by pid, from ``ip netns pids``), the namespaces (and with them their veths) and the test's
own veth.  Namespaces of an earlier run whose process is gone are removed at start.
Needs root (CAP_NET_ADMIN); :func:`unavailable` says why it cannot run here.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from dataclasses import dataclass

__all__ = ["Host", "Network", "unavailable"]

PREFIX = "bfnet"  # namespace names: bfnet<pid>-<host>


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip() or r.stdout.strip()}")
    return r


def unavailable() -> str | None:
    """Why this user may not make network namespaces (not root), or None. As root, a namespace
    that cannot be made raises: make test runs as root, and there that is a broken machine."""
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_NET_ADMIN): run the test as root"
    name = f"{PREFIX}{os.getpid()}-probe"
    r = _ip("netns", "add", name, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"ip netns add failed as root: {r.stderr.strip()}")
    _ip("netns", "del", name, check=False)
    return None


def _netns_pids(ns: str) -> list[int]:
    r = _ip("netns", "pids", ns, check=False)
    return [int(p) for p in r.stdout.split() if p.isdigit()]


def _remove_namespace(ns: str) -> None:
    pids = _netns_pids(ns)
    for sig in (signal.SIGCONT, signal.SIGKILL):
        for pid in pids:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + 10
    while _netns_pids(ns) and time.monotonic() < deadline:
        time.sleep(0.05)
    _ip("netns", "del", ns, check=False)


def clean_stale() -> None:
    """Remove the namespaces of earlier runs whose process is gone (a killed test run)."""
    out = _ip("netns", "list", check=False).stdout
    for m in re.finditer(rf"^({PREFIX}(\d+)-\S+)", out, re.M):
        pid = int(m.group(2))
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            _remove_namespace(m.group(1))
        except PermissionError:
            pass


@dataclass
class Host:
    name: str
    ns: str
    addr: str
    switch_port: str  # its veth's name on the bridge side

    def cmd(self, argv: list[str]) -> list[str]:
        """``argv`` run inside this host's namespace."""
        return ["ip", "netns", "exec", self.ns, *argv]

    def run(self, argv: list[str], **kw) -> subprocess.CompletedProcess:
        kw.setdefault("capture_output", True)
        kw.setdefault("text", True)
        kw.setdefault("timeout", 120)
        return subprocess.run(self.cmd(argv), **kw)

    def popen(self, argv: list[str], **kw) -> subprocess.Popen:
        return subprocess.Popen(self.cmd(argv), **kw)


class Network:
    """A bridge and hosts on ``10.231.<k>.0/24``; the test process is ``.1``."""

    def __init__(self):
        pid = os.getpid()
        self.tag = f"{PREFIX}{pid}"
        self.subnet = f"10.231.{pid % 200 + 20}"
        self.switch = f"{self.tag}-sw"
        self.own_veth = f"bf{pid}"[:15]  # the test's own end, in the machine's namespace
        self.hosts: dict[str, Host] = {}
        self._made: list[str] = []

    def __enter__(self) -> Network:
        clean_stale()
        try:
            self._ns(self.switch)
            sw = ["ip", "-n", self.switch]
            subprocess.run([*sw, "link", "add", "br0", "type", "bridge"], check=True, capture_output=True)
            subprocess.run([*sw, "link", "set", "br0", "up"], check=True, capture_output=True)
            # the test process reaches the hosts through its own port on the bridge
            _ip("link", "add", "name", self.own_veth, "type", "veth", "peer", "name", "p1", "netns", self.switch)
            self._attach("p1")
            _ip("addr", "add", f"{self.subnet}.1/24", "dev", self.own_veth)
            _ip("link", "set", self.own_veth, "up")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _ns(self, name: str) -> None:
        _ip("netns", "add", name)
        self._made.append(name)
        _ip("-n", name, "link", "set", "lo", "up")

    def _attach(self, port: str) -> None:
        _ip("-n", self.switch, "link", "set", port, "master", "br0")
        _ip("-n", self.switch, "link", "set", port, "up")

    def host(self, name: str) -> Host:
        """A new host ``name`` at the next address, its eth0 on the bridge."""
        octet = len(self.hosts) + 2
        ns = f"{self.tag}-{name}"
        self._ns(ns)
        port = f"p{octet}"
        _ip("-n", ns, "link", "add", "name", "eth0", "type", "veth", "peer", "name", port, "netns", self.switch)
        self._attach(port)
        _ip("-n", ns, "addr", "add", f"{self.subnet}.{octet}/24", "dev", "eth0")
        _ip("-n", ns, "link", "set", "eth0", "up")
        h = self.hosts[name] = Host(name, ns, f"{self.subnet}.{octet}", port)
        return h

    def cut(self, host: Host) -> None:
        """Pull the host's cable: its bridge port goes down (nothing passes either way)."""
        _ip("-n", self.switch, "link", "set", host.switch_port, "down")

    def mend(self, host: Host) -> None:
        _ip("-n", self.switch, "link", "set", host.switch_port, "up")

    def close(self) -> None:
        for ns in reversed(self._made):
            _remove_namespace(ns)  # its veths go with it, and so does the test's own peer
        self._made.clear()
        _ip("link", "del", self.own_veth, check=False)
