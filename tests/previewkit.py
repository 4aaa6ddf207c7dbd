"""Kit for the ``bakefarm preview`` tests: a real asset repository (a bare remote, the team's clone
that pushes, artists' clones), a real farm watching it (uvicorn, SQLite, the repository watcher at
preview quality, two real C++ workers ``bakefarm-worker run``) and the CLI as a child process run
inside an artist's clone.

The zone: ``harbour``, 64 m a side at 32 texels (2 m texels), 3 levels, tiles of 8 texels (16 jobs
on level 0), a ground quad and one building (``geometry/building.glb``, a closed box that
:func:`move_building` moves), lighting ``noon`` (sun, sky, point and spot lights) and ``dusk``
(an environment map).  4 samples a texel at preview quality, 8 at final.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for _p in (REPO / "tests" / "farm", REPO / "scheduler" / "tests"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import farmkit  # noqa: E402
import vcskit  # noqa: E402
import zonekit  # noqa: E402
from farmkit import BAKEFARM, SUBMIT_TOKEN, WORKER_TOKEN, ThreadServer, make_settings, wait_until  # noqa: E402
from vcskit import git  # noqa: E402

ZONE = "harbour"
ZONE_TOML = """\
resolution = 32
levels = [1.0, 4.0, 10.0]

[bounds]
x0 = -32.0
z0 = -32.0
x1 = 32.0
z1 = 32.0

[bake]
seed = 5
ao_radius = 6.0
max_bounces = 4
tile_size = 8

[quality.preview]
samples = 4

[quality.final]
samples = 8
"""

BOX = [0, 3, 2, 0, 2, 1, 4, 5, 6, 4, 6, 7, 0, 4, 7, 0, 7, 3, 1, 2, 6, 1, 6, 5, 0, 1, 5, 0, 5, 4, 3, 7, 6, 3, 6, 2]


def building_glb(path: Path, x: float, z: float, size: float = 6.0, height: float = 8.0) -> None:
    """A closed box ``size`` a side centred on (x, z), from 1 m below the ground to ``height``."""
    h = size / 2
    x0, x1, z0, z1, y0, y1 = x - h, x + h, z - h, z + h, -1.0, height
    p = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (x0, y0, z1), (x1, y0, z1), (x1, y1, z1),
         (x0, y1, z1)]
    farmkit._glb(path, p, BOX, albedo=(0.6, 0.5, 0.4))


def make_zone(work: Path) -> Path:
    z = work / "zones" / ZONE
    (z / "geometry").mkdir(parents=True)
    (z / "lighting").mkdir()
    (z / "sky").mkdir()
    (z / "zone.toml").write_text(ZONE_TOML)
    farmkit._glb(z / "geometry" / "ground.glb", [(-40, 0, -40), (40, 0, -40), (40, 0, 40), (-40, 0, 40)],
                 [0, 2, 1, 0, 3, 2])
    building_glb(z / "geometry" / "building.glb", -10.0, 6.0)
    (z / "lighting" / "noon.toml").write_text(zonekit.NOON_TOML)
    (z / "lighting" / "dusk.toml").write_text(zonekit.DUSK_TOML)
    import numpy as np

    zonekit.write_exr(z / "sky" / "dusk.exr", np.full((8, 16, 3), 0.5, np.float32))
    return z


def move_building(clone: Path, x: float, z: float) -> None:
    building_glb(clone / "zones" / ZONE / "geometry" / "building.glb", x, z)


def set_sun(clone: Path, azimuth: float, tod: str = "noon") -> None:
    p = clone / "zones" / ZONE / "lighting" / f"{tod}.toml"
    p.write_text(re.sub(r"^azimuth = .*$", f"azimuth = {azimuth}", p.read_text(), count=1, flags=re.M))


def worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


class PreviewFarm:
    """The remote, the team's clone ``team`` (pushes like people do), and the farm watching the
    remote with two real workers; :meth:`artist` clones for an artist."""

    def __init__(self, tmp: Path, db_url: str):
        from bakefarm.vcs.config import VcsConfig

        self.tmp = tmp
        self.remote = tmp / "remote.git"
        git(tmp, "init", "-q", "--bare", "-b", "main", str(self.remote))
        self.team = tmp / "team"
        git(tmp, "clone", "-q", str(self.remote), str(self.team))
        make_zone(self.team)
        vcskit.commit_all(self.team, "harbour")
        self.vcs = VcsConfig.for_data_dir(tmp / "farm", "file://" + str(self.remote), author_name=vcskit.FARM_NAME,
                                          author_email=vcskit.FARM_EMAIL, quality="preview", poll_interval_s=3600,
                                          push_backoff_s=0.05)
        self.server = ThreadServer(make_settings(tmp, db_url, heartbeat_interval_s=0.5, lease_seconds=30.0), self.vcs)
        self.url = self.server.url
        self.workers = [self._worker(i) for i in range(2)]
        self.wait_idle()

    def _worker(self, i: int) -> subprocess.Popen:
        cache = self.tmp / f"cache{i}"
        cache.mkdir(exist_ok=True)
        return subprocess.Popen([str(worker_exe()), "run", "--server", self.url, "--token", WORKER_TOKEN,
                                 "--name", f"w{i}", "--cache", str(cache), "--threads", "1", "--wait", "1",
                                 "--backoff-max", "1"], stdout=open(self.tmp / f"w{i}.log", "ab"),
                                stderr=subprocess.STDOUT)

    @property
    def watcher(self):
        return self.server.app.state.vcs

    def wait_idle(self, timeout: float = 600.0) -> None:
        """Until the watcher has fetched, baked and checked in what the remote holds."""
        head = self.head()
        self.watcher.trigger("test")

        def done():
            s = self.watcher.snapshot()
            return s.get("last_commit") is not None and not s["products"] and not s["groups"] and \
                self._processed(s, head)

        wait_until(done, timeout, "the farm's watcher to check in")

    def _processed(self, snap: dict, head: str) -> bool:
        last = snap.get("last_commit")
        if last is None:
            return False
        r = subprocess.run(["git", "merge-base", "--is-ancestor", head, last], cwd=self.remote, capture_output=True)
        return r.returncode == 0

    def head(self) -> str:
        return git(self.remote, "rev-parse", "main")

    def push(self, message: str) -> str:
        """Commit and push the team clone's changes, then wait for the farm's check-in."""
        vcskit.pull(self.team)
        sha = vcskit.commit_all(self.team, message)
        self.wait_idle()
        vcskit.pull(self.team)
        return sha

    def artist(self, name: str) -> Path:
        clone = self.tmp / name
        git(self.tmp, "clone", "-q", str(self.remote), str(clone))
        return clone

    def bakes(self) -> list[dict]:
        with farmkit.submitter(self.url) as c:
            return c.get("/bakes", params={"limit": 1000}).json()

    def missing(self, shas: list[str]) -> list[str]:
        with farmkit.submitter(self.url) as c:
            return c.post("/blobs/missing", json={"sha256": shas}).json()["missing"]

    def freeze(self) -> None:
        for p in self.workers:
            p.send_signal(signal.SIGSTOP)

    def thaw(self) -> None:
        for p in self.workers:
            p.send_signal(signal.SIGCONT)

    def close(self) -> None:
        for p in self.workers:
            farmkit.stop_process(p, 20)
        self.server.stop()


def cli_env(url: str | None, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("BAKEFARM_ARTIST_TOKEN", "BAKEFARM_SUBMIT_TOKEN")}
    env.update(vcskit.GIT_ENV)
    if url is not None:
        env.update(BAKEFARM_SERVER=url, BAKEFARM_SUBMIT_TOKEN=SUBMIT_TOKEN)
    env.update(extra)
    return env


def preview_process(clone: Path, *args: str, url: str | None = None, env: dict | None = None,
                    timeout: float = 600) -> subprocess.CompletedProcess:
    """``bakefarm preview ARGS`` as a child process inside ``clone`` (output captured, not a terminal)."""
    return subprocess.run([BAKEFARM, "preview", *args], cwd=str(clone), capture_output=True, text=True,
                          timeout=timeout, env={**cli_env(url), **(env or {})})


def preview(clone: Path, *args: str, url: str | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    """``bakefarm preview --repo CLONE ARGS`` through ``bakefarm.cli.main`` in this process (a child
    process costs seconds of imports a call on this shared machine), with the environment of
    :func:`cli_env` for the call and stdout / stderr captured (not a terminal)."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    from bakefarm.cli import main

    saved = dict(os.environ)
    out, err = io.StringIO(), io.StringIO()
    os.environ.clear()
    os.environ.update({**cli_env(url), **(env or {})})
    try:
        with redirect_stdout(out), redirect_stderr(err):
            rc = main(["preview", "--repo", str(clone), *args])
    finally:
        os.environ.clear()
        os.environ.update(saved)
    return subprocess.CompletedProcess(["bakefarm", "preview", *args], rc, out.getvalue(), err.getvalue())


def bakefarm(cwd: Path, *args: str, env: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([BAKEFARM, *args], cwd=str(cwd), capture_output=True, text=True, timeout=timeout,
                          env={**cli_env(None), **(env or {})})


def status(clone: Path) -> list[str]:
    """``git status --porcelain`` lines of a clone (skip-worktree files are not listed)."""
    r = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=str(clone), capture_output=True,
                       text=True, check=True, env=cli_env(None))
    return [ln for ln in r.stdout.splitlines() if ln]


def tree_bytes(root: Path, sub: str) -> dict[str, bytes]:
    base = root / sub
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(base.rglob("*")) if p.is_file()}


def head_bytes(clone: Path, path: str, rev: str = "HEAD") -> bytes | None:
    r = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=str(clone), capture_output=True)
    return r.stdout if r.returncode == 0 else None


def wait_for(pred, timeout: float = 120.0, what: str = "condition"):
    return wait_until(pred, timeout, what)


def sleep_past_mtime() -> None:
    """Let the next write get a different modification time than the last (coarse file systems)."""
    time.sleep(0.02)
