"""Test helpers for the watcher: real git repositories (a bare "remote" and clones) in temp dirs."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import zonekit

GIT_ENV = {
    "GIT_AUTHOR_NAME": "Ada Artist", "GIT_AUTHOR_EMAIL": "ada@example.com",
    "GIT_COMMITTER_NAME": "Ada Artist", "GIT_COMMITTER_EMAIL": "ada@example.com",
    "GIT_CONFIG_GLOBAL": "/dev/null", "GIT_CONFIG_NOSYSTEM": "1", "GIT_TERMINAL_PROMPT": "0",
}

FARM_NAME = "bakefarm-test"
FARM_EMAIL = "farm@bakefarm.test"


def git(cwd: Path | str, *args: str, check: bool = True, env: dict | None = None) -> str:
    e = dict(os.environ)
    e.update(GIT_ENV)
    if env:
        e.update(env)
    r = subprocess.run(["git", *args], cwd=str(cwd), env=e, capture_output=True, text=True)
    if check and r.returncode != 0:
        raise RuntimeError(f"git {' '.join(args)} failed ({r.returncode}): {r.stderr.strip()}")
    return r.stdout.strip()


def make_remote(tmp: Path, zones=("harbour", "oldtown")) -> tuple[Path, Path]:
    """A bare remote ``tmp/remote.git`` on branch main with tiny zones, and a clone ``tmp/work``."""
    remote = tmp / "remote.git"
    git(tmp, "init", "-q", "--bare", "-b", "main", str(remote))
    work = tmp / "work"
    git(tmp, "clone", "-q", str(remote), str(work))
    for z in zones:
        zonekit.make_zone(work, z)
    (work / "README.md").write_text("asset repo\n")
    git(work, "add", "-A")
    git(work, "commit", "-q", "-m", "zones")
    git(work, "push", "-q", "origin", "main")
    return remote, work


def commit_all(work: Path, message: str, push: bool = True) -> str:
    git(work, "add", "-A")
    git(work, "commit", "-q", "-m", message)
    if push:
        git(work, "push", "-q", "origin", "main")
    return git(work, "rev-parse", "HEAD")


def pull(work: Path) -> None:
    git(work, "pull", "-q", "--no-rebase", "origin", "main")


def log(repo: Path, rev: str = "main", fmt: str = "%H %ae %s") -> list[str]:
    return git(repo, "log", "--first-parent", f"--format={fmt}", rev).splitlines()


def changed_files(repo: Path, commit: str) -> list[str]:
    return sorted(git(repo, "show", "--name-only", "--format=", commit).splitlines())


def message(repo: Path, commit: str) -> str:
    return git(repo, "log", "-1", "--format=%B", commit)


def set_sun(work: Path, zone: str, tod: str, azimuth: float) -> None:
    p = work / "zones" / zone / "lighting" / f"{tod}.toml"
    text = p.read_text()
    import re

    p.write_text(re.sub(r"^azimuth = .*$", f"azimuth = {azimuth}", text, count=1, flags=re.M))


def move_ground(work: Path, zone: str, dy: float = 0.5) -> None:
    """A geometry edit: the ground quad plus a box-ish wall moved by ``dy``."""
    pos = [(-20, dy, -20), (-20, dy, 20), (20, dy, 20), (-20, dy, -20), (20, dy, 20), (20, dy, -20)]
    (work / "zones" / zone / "geometry" / "ground.glb").write_bytes(zonekit.glb_bytes(pos))
