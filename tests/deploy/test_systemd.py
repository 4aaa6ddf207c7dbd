"""deploy/systemd/bakefarm-worker.service: `systemd-analyze verify` finds nothing (unknown keys,
bad values and a missing executable are all reported), its sandbox scores an exposure of at
most 2.0 in `systemd-analyze security --offline`, and a broken unit fails both. The unit is
checked with its ExecStart pointing at the built worker (verify checks the binary exists)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from deploykit import DEPLOY, run, tool

UNIT = DEPLOY / "systemd/bakefarm-worker.service"
ENV_EXAMPLE = DEPLOY / "systemd/worker.env.example"
INSTALLED_BINARY = "/usr/local/bin/bakefarm-worker"
EXPOSURE_MAX = 20  # systemd-analyze's --threshold counts tenths: 2.0


def local_copy(tmp_path: Path, worker: Path, text: str | None = None) -> Path:
    text = (text or UNIT.read_text()).replace(INSTALLED_BINARY, str(worker))
    text = text.replace("EnvironmentFile=/etc/bakefarm/worker.env", f"EnvironmentFile={ENV_EXAMPLE}")
    path = tmp_path / UNIT.name
    path.write_text(text)
    return path


def verify(path: Path) -> str:
    p = run([tool("systemd-analyze"), "verify", str(path)])
    return (p.stdout + p.stderr).strip() + ("" if p.returncode == 0 else f"\n(exit {p.returncode})")


def exposure_ok(path: Path) -> tuple[bool, str]:
    p = run([tool("systemd-analyze"), "security", "--offline=true", f"--threshold={EXPOSURE_MAX}", str(path)])
    level = re.search(r"Overall exposure level for \S+: ([\d.]+)", p.stdout)
    return p.returncode == 0, level.group(1) if level else p.stdout[-300:]


def test_the_unit_verifies_clean(tmp_path, worker):
    assert verify(local_copy(tmp_path, worker)) == ""


def test_the_sandbox_is_tight(tmp_path, worker):
    ok, level = exposure_ok(local_copy(tmp_path, worker))
    assert ok, f"exposure {level} > {EXPOSURE_MAX / 10}"


def test_the_unit_says_what_docs_deploy_promises():
    text = UNIT.read_text()
    for line in (
        "Nice=19",
        "EnvironmentFile=/etc/bakefarm/worker.env",
        "Restart=on-failure",
        "RestartPreventExitStatus=2",
        "DynamicUser=yes",
        "ProtectSystem=strict",
        "NoNewPrivileges=yes",
    ):
        assert f"\n{line}\n" in text, line
    assert "BAKEFARM_WORKER_TOKEN" not in text.split("ExecStart=")[1].splitlines()[0]  # never on a command line
    env = dict(line.split("=", 1) for line in ENV_EXAMPLE.read_text().splitlines() if "=" in line and line[0] != "#")
    assert set(env) == {"BAKEFARM_SERVER", "BAKEFARM_WORKER_TOKEN"}


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (("Nice=19", "Nicenes=19"), "Unknown key 'Nicenes'"),
        (("Nice=19", "Nice=99"), "Nice"),
        (("Type=exec", "Type=forking-ish"), "service type"),
    ],
    ids=["misspelt key", "value out of range", "unknown value"],
)
def test_a_broken_unit_fails_verify(tmp_path, worker, edit, named):
    broken = local_copy(tmp_path, worker, UNIT.read_text().replace(*edit))
    assert named in verify(broken)


def test_a_unit_without_its_sandbox_fails_the_exposure_check(tmp_path, worker):
    text = UNIT.read_text()
    bare = "\n".join(
        line
        for line in text.splitlines()
        if not re.match(r"(Protect|Private|Restrict|SystemCall|Capability|NoNewPrivileges|DynamicUser)", line)
    )
    ok, level = exposure_ok(local_copy(tmp_path, worker, bare))
    assert not ok and float(level) > EXPOSURE_MAX / 10, level
