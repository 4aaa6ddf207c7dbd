"""Helpers for the farm tests (fixtures are re-exported by conftest.py): a real database (SQLite file, or PostgreSQL
started here on loopback), a real uvicorn server on an ephemeral loopback port, tiny zones, simulated workers.

Every test that takes ``db_url`` runs twice: on SQLite and on PostgreSQL.  The PostgreSQL
cluster is Debian's postgresql (initdb/pg_ctl), started once per session in a temporary folder
as the ``postgres`` user (root cannot run it), on 127.0.0.1 only; each test gets a new database.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pygltflib
import pytest

REPO = Path(__file__).resolve().parents[2]
PG_BIN = Path(os.environ.get("BAKEFARM_PG_BIN", "/usr/lib/postgresql/15/bin"))
BAKEFARM = str(Path(sys.executable).parent / "bakefarm")  # the console script
WORKER_TOKEN = "worker-secret-0123"
SUBMIT_TOKEN = "submit-secret-4567"
_db_counter = itertools.count(1)


# --------------------------------------------------------------------------- PostgreSQL


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresCluster:
    def __init__(self):
        if not (PG_BIN / "initdb").exists():
            pytest.fail(f"PostgreSQL is not installed ({PG_BIN}/initdb missing): apt-get install postgresql "
                        "(make setup does)")
        self.dir = Path(tempfile.mkdtemp(prefix="bakefarm-pg-"))
        self.port = _free_port()
        self.as_user: list[str] = []
        if os.geteuid() == 0:
            subprocess.run(["id", "postgres"], check=True, capture_output=True)
            shutil.chown(self.dir, "postgres", "postgres")
            self.as_user = ["runuser", "-u", "postgres", "--"]
        data, sock = self.dir / "data", self.dir / "sock"
        self._run([str(PG_BIN / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust", "-E", "UTF8",
                   "--no-sync", "--no-instructions"])
        self._run(["mkdir", "-p", str(sock)])
        opts = (f"-p {self.port} -k {sock} -c listen_addresses=127.0.0.1 -c fsync=off "
                "-c synchronous_commit=off -c full_page_writes=off -c max_connections=200")
        self._run([str(PG_BIN / "pg_ctl"), "-D", str(data), "-o", opts, "-l", str(self.dir / "log"), "-w",
                   "-t", "60", "start"])

    def _run(self, cmd):
        r = subprocess.run(self.as_user + cmd, capture_output=True, text=True, timeout=120)
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)}: {r.stderr or r.stdout}")

    def url(self, db: str = "postgres") -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{db}"

    def new_database(self) -> str:
        import psycopg

        name = f"farm_{os.getpid()}_{next(_db_counter)}"
        with psycopg.connect(f"host=127.0.0.1 port={self.port} user=postgres dbname=postgres",
                             autocommit=True) as c:
            c.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self):
        try:
            self._run([str(PG_BIN / "pg_ctl"), "-D", str(self.dir / "data"), "-m", "immediate", "stop"])
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(scope="session")
def postgres():
    cluster = PostgresCluster()
    yield cluster
    cluster.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'farm.db'}"
    return request.getfixturevalue("postgres").new_database()


# --------------------------------------------------------------------------- servers


class ThreadServer:
    """The real app under uvicorn in a thread, on 127.0.0.1:<ephemeral port>."""

    def __init__(self, settings, vcs=None, wrap=None):
        """``wrap(app)`` -> the ASGI app uvicorn serves (tests/farm/contractkit.py records the wire)."""
        import uvicorn

        from bakefarm_service import create_app

        self.settings = settings
        self.app = create_app(settings) if vcs is None else create_app(settings, vcs=vcs)
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        served = self.app if wrap is None else wrap(self.app)
        from bakefarm_service.coalesce import CoalescingHttpToolsProtocol  # as bakefarm serve

        self.server = uvicorn.Server(uvicorn.Config(served, log_level="warning", access_log=False,
                                                    timeout_graceful_shutdown=1, lifespan="on",
                                                    http=CoalescingHttpToolsProtocol))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 60
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the server did not start")
            time.sleep(0.01)

    @property
    def state(self):
        return self.app.state.farm

    def stop(self):
        self.server.should_exit = True
        self.thread.join(timeout=30)
        self.sock.close()


def make_settings(tmp_path: Path, db_url: str, **kw):
    from bakefarm_service import Settings

    base = dict(data_dir=tmp_path / "farm", db_url=db_url, worker_token=WORKER_TOKEN, submit_token=SUBMIT_TOKEN,
                lease_seconds=30.0, heartbeat_interval_s=5.0, expiry_check_s=0.2, log_level="WARNING")
    base.update(kw)
    return Settings(**base)


@pytest.fixture
def start_farm(tmp_path, db_url):
    """``start_farm(**settings)`` -> a running ThreadServer (stopped after the test)."""
    servers = []

    def start(**kw):
        s = ThreadServer(make_settings(tmp_path, db_url, **kw))
        servers.append(s)
        return s

    yield start
    for s in servers:
        s.stop()


@pytest.fixture
def farm(start_farm):
    return start_farm()


class ServeProcess:
    """``bakefarm serve`` as a child process (for kill -9 and restart)."""

    def __init__(self, tmp_path: Path, db_url: str, *extra: str, env=None):
        self.tmp_path, self.db_url, self.extra = tmp_path, db_url, extra
        self.env = {**os.environ, **(env or {})}
        self.proc = None
        self.url = None

    def start(self, timeout: float = 60.0):
        ready = self.tmp_path / f"ready-{time.monotonic_ns()}"
        cmd = [BAKEFARM, "serve", "--port", "0", "--data", str(self.tmp_path / "farm"),
               "--db", self.db_url, "--worker-token", WORKER_TOKEN, "--submit-token", SUBMIT_TOKEN,
               "--log-level", "WARNING", "--ready-file", str(ready), *self.extra]
        self.log = open(self.tmp_path / "serve.log", "ab")
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=self.env)
        deadline = time.monotonic() + timeout
        while not ready.exists():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(f"bakefarm serve did not start: {(self.tmp_path / 'serve.log').read_text()}")
            time.sleep(0.05)
        self.url = ready.read_text().strip()
        return self

    def kill(self):
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=30)

    def stop(self):
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.kill()
        if getattr(self, "log", None):
            self.log.close()


# --------------------------------------------------------------------------- zones


def _glb(path: Path, positions, indices, albedo=(0.5, 0.5, 0.5)) -> None:
    positions = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
    indices = np.asarray(indices, dtype=np.uint32).reshape(-1)
    blob = positions.tobytes() + indices.tobytes()
    g = pygltflib.GLTF2(
        scene=0, scenes=[pygltflib.Scene(nodes=[0])], nodes=[pygltflib.Node(mesh=0)],
        meshes=[pygltflib.Mesh(primitives=[pygltflib.Primitive(attributes=pygltflib.Attributes(POSITION=0),
                                                               indices=1, material=0)])],
        materials=[pygltflib.Material(pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
            baseColorFactor=[*albedo, 1.0]))],
        accessors=[pygltflib.Accessor(bufferView=0, componentType=pygltflib.FLOAT, count=len(positions),
                                      type=pygltflib.VEC3, min=positions.min(0).tolist(),
                                      max=positions.max(0).tolist()),
                   pygltflib.Accessor(bufferView=1, componentType=pygltflib.UNSIGNED_INT, count=len(indices),
                                      type=pygltflib.SCALAR)],
        bufferViews=[pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=positions.nbytes),
                     pygltflib.BufferView(buffer=0, byteOffset=positions.nbytes, byteLength=indices.nbytes)],
        buffers=[pygltflib.Buffer(byteLength=len(blob))])
    g.set_binary_blob(blob)
    path.parent.mkdir(parents=True, exist_ok=True)
    g.save_binary(str(path))


ZONE_TOML = """\
resolution = {resolution}
levels = [1.0, 4.0]
geometry = ["geometry/city.glb"]

[bounds]
x0 = -16.0
z0 = -16.0
x1 = 16.0
z1 = 16.0

[bake]
seed = 3
ao_radius = 4.0
max_bounces = 4
tile_size = {tile}

[quality.preview]
samples = 4

[quality.final]
samples = 16
"""

NOON = """\
[sun]
azimuth = 135.0
elevation = 40.0
irradiance = 800.0

[sky]
type = "gradient"
zenith = [0.2, 0.4, 0.9]
horizon = [0.6, 0.7, 0.9]
ground = [0.1, 0.1, 0.1]
"""


def make_zone(base: Path, name: str = "plaza", resolution: int = 16, tile: int = 8) -> Path:
    """A tiny zone: a ground quad and one closed box.  16 texels, tiles of 8: 5 irradiance
    jobs (4 on L0, 1 on L1), 5 ao jobs, 4 height jobs."""
    z = base / name
    h = 20.0
    ground = ([(-h, 0, -h), (h, 0, -h), (h, 0, h), (-h, 0, h)], [0, 2, 1, 0, 3, 2])
    (x0, y0, z0), (x1, y1, z1) = (-3, -1, -3), (3, 6, 3)
    p = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    i = [0, 3, 2, 0, 2, 1, 4, 5, 6, 4, 6, 7, 0, 4, 7, 0, 7, 3, 1, 2, 6, 1, 6, 5, 0, 1, 5, 0, 5, 4, 3, 7, 6, 3, 6, 2]
    pos = ground[0] + p
    idx = ground[1] + [k + 4 for k in i]
    _glb(z / "geometry" / "city.glb", pos, idx)
    (z / "zone.toml").write_text(ZONE_TOML.format(resolution=resolution, tile=tile))
    (z / "lighting").mkdir(parents=True, exist_ok=True)
    (z / "lighting" / "noon.toml").write_text(NOON)
    return z


@pytest.fixture
def zone(tmp_path) -> Path:
    return make_zone(tmp_path / "assets" / "zones")


def submitter(url: str):
    import httpx

    return httpx.Client(base_url=url + "/api/v1", headers={"Authorization": f"Bearer {SUBMIT_TOKEN}"}, timeout=60)


def submit_zone(url: str, zone_dir: Path, tod: str | None = "noon", products=("irradiance",), **kw) -> list[dict]:
    from bakefarm.farm_cli import submit

    with submitter(url) as c:
        return submit(c, zone_dir, tod, products, **kw)


def wait_bake(url: str, bake_id: str, states=("done", "failed", "cancelled"), timeout: float = 60.0) -> dict:
    with submitter(url) as c:
        deadline = time.monotonic() + timeout
        while True:
            b = c.get(f"/bakes/{bake_id}").json()
            if b["state"] in states:
                return b
            if time.monotonic() > deadline:
                raise AssertionError(f"bake {bake_id} still {b['state']} after {timeout}s: {b}")
            time.sleep(0.05)


def stop_process(proc: subprocess.Popen, timeout: float = 30.0) -> None:
    """End a worker (or server) process: SIGCONT (a test may have stopped it), SIGTERM, and
    SIGKILL if it has not exited within ``timeout`` seconds."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGCONT)
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def wait_until(pred, timeout: float = 30.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def json_lines(path: Path) -> list[dict]:
    """The JSON objects among a log's lines (a worker's --log-format json), the rest skipped."""
    import json

    out = []
    for line in path.read_text(errors="replace").splitlines() if path.exists() else []:
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
    return out
