"""Git LFS in the watched repository (bakefarm.vcs.lfs), against a real LFS server (giftless,
started on 127.0.0.1 by the test, HTTP Basic) and the real git-lfs client (Debian): an artist
pushes geometry and sky maps as LFS pointers; the farm reads them through the server, bakes
(the C++ worker), checks the EXRs in as pointers with their objects uploaded before the branch
moves; another artist's clone pulls real EXRs. A local repository keeps its objects in its own
lfs/objects (git-lfs's standalone file transfer). A server that is down stops the check-in
before the branch moves, with a message naming the server and no password."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import lfskit
import pytest
import vcskit
import zonekit
from test_vcs import FakeBackend, config_for, farm_commits, git_bytes
from vcskit import FARM_EMAIL, FARM_NAME, git

from bakefarm.vcs.changes import Planner, ProductKey
from bakefarm.vcs.lfs import LfsError, Pointer, parse_pointer, pointer_of
from bakefarm.vcs.repo import AssetRepo
from bakefarm.vcs.watcher import Watcher

REPO = Path(__file__).resolve().parents[2]
ARTIST = ("ada", "ada-lfs-secret")
FARM = ("farm", "farm-lfs-secret")
PATTERNS = ["*.glb", "zones/**/*.exr", "baked/**/*.exr"]
EXR_MAGIC = b"\x76\x2f\x31\x01"


@pytest.fixture
def server(tmp_path):
    s = lfskit.start_server(tmp_path / "giftless", dict([ARTIST, FARM]))
    yield s
    s.stop()


def lfs_remote(tmp_path: Path, lfs_url: str | None) -> tuple[Path, Path, dict]:
    """A bare remote whose zone files an artist pushed with git-lfs, the artist's clone and the
    environment that gives git-lfs the artist's credentials."""
    bare, work = tmp_path / "remote.git", tmp_path / "work"
    env = lfskit.credential_env(*ARTIST)
    git(tmp_path, "init", "-q", "--bare", "-b", "main", str(bare))
    git(tmp_path, "clone", "-q", str(bare), str(work))
    lfskit.lfs_clone(work, lfs_url, PATTERNS)
    zonekit.make_zone(work, "harbour")
    git(work, "add", "-A")
    git(work, "commit", "-q", "-m", "zones in LFS")
    git(work, "push", "-q", "origin", "main", env=env)
    return bare, work, env


def farm_url(server) -> str:
    return server.url().replace("http://", f"http://{FARM[0]}:{FARM[1]}@")


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# --------------------------------------------------------------------------- pointers


def test_pointers_are_the_canonical_three_lines_only():
    p = pointer_of(b"hello")
    assert parse_pointer(p.text()) == p == Pointer(sha256(b"hello"), 5)
    assert p.text() == (
        b"version https://git-lfs.github.com/spec/v1\n"
        b"oid sha256:2cf24dba5fb0a30e26e83b2ac5b9e29e1b161e5c1fa7425e73043362938b9824\nsize 5\n"
    )
    assert parse_pointer(p.text().replace(b"\n", b"\r\n")) is None
    assert parse_pointer(p.text() + b"ext-0-foo sha256:00\n") is None
    assert parse_pointer(p.text().replace(b"spec/v1", b"spec/v2")) is None
    assert parse_pointer(p.text().replace(b"size 5", b"size 05")) is None
    assert parse_pointer(b"glTF" + p.text()) is None
    assert parse_pointer(b"x" * 2000) is None


# --------------------------------------------------------------------------- end to end


def _worker() -> Path:
    path = Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))
    if not path.exists():  # a missing build is a failure, not a skip
        pytest.fail(f"the C++ worker is not built: {path} (run make build)")
    return path


def test_the_farm_reads_lfs_geometry_and_checks_exrs_in_through_lfs(tmp_path, server):
    bare, work, env = lfs_remote(tmp_path, server.url())
    glb = (work / "zones/harbour/geometry/ground.glb").read_bytes()
    pushed = parse_pointer(git_bytes(bare, "main:zones/harbour/geometry/ground.glb"))
    assert pushed == pointer_of(glb) and server.objects()[pushed.oid] == len(glb)  # git-lfs pushed it
    before = set(server.objects())

    cmd = [
        sys.executable,
        "-m",
        "bakefarm.cli",
        "watch",
        "file://" + str(bare),
        "--local",
        "--once",
        "--samples",
        "4",
        "--threads",
        "2",
        "--data",
        str(tmp_path / "farm"),
        "--worker",
        str(_worker()),
        "--author-name",
        FARM_NAME,
        "--author-email",
        FARM_EMAIL,
        "--poll",
        "1",
    ]
    run_env = {**os.environ, **vcskit.GIT_ENV, "BAKEFARM_VCS_LFS_URL": farm_url(server)}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=run_env)
    assert r.returncode == 0, r.stderr
    assert FARM[1] not in r.stdout + r.stderr  # the password is never printed
    (c,) = farm_commits(bare)

    # the EXRs went in as pointers, the previews and manifests as files; the objects are on the server
    exrs = [p for p in git(bare, "ls-tree", "-r", "--name-only", c).splitlines() if p.startswith("baked/")]
    assert {p.rsplit(".", 1)[1] for p in exrs} == {"exr", "png", "json"}
    uploaded = set(server.objects()) - before
    for path in exrs:
        data = git_bytes(bare, f"{c}:{path}")
        pointer = parse_pointer(data)
        assert (pointer is not None) == path.endswith(".exr"), path
        if pointer is not None:
            assert pointer.oid in uploaded and server.objects()[pointer.oid] == pointer.size
    assert len(uploaded) == sum(p.endswith(".exr") for p in exrs) == 4  # noon, dusk, ao, height

    # the manifest records the real bytes' sha256: the pointer's oid
    manifest = json.loads(git_bytes(bare, f"{c}:baked/harbour/noon/manifest.json"))
    noon = parse_pointer(git_bytes(bare, f"{c}:baked/harbour/noon/irradiance.exr"))
    assert manifest["products"]["irradiance"]["files"]["irradiance.exr"] == noon.oid

    # another artist's clone gets real EXRs through git-lfs
    clone = tmp_path / "other"
    git(tmp_path, "clone", "-q", str(bare), str(clone), env=env)
    git(clone, "lfs", "install", "--local")
    git(clone, "lfs", "pull", env=env)
    exr = (clone / "baked/harbour/noon/irradiance.exr").read_bytes()
    assert exr[:4] == EXR_MAGIC and sha256(exr) == noon.oid
    assert (clone / "zones/harbour/geometry/ground.glb").read_bytes() == glb

    # the farm baked the real geometry: its inputs hash is that of the same zone without LFS
    (tmp_path / "plain").mkdir()
    plain_bare, _ = vcskit.make_remote(tmp_path / "plain", zones=("harbour",))
    plain_cfg = config_for(tmp_path / "plain", str(plain_bare), samples=4)  # as --samples 4 above
    plain = Planner(AssetRepo(plain_cfg), plain_cfg)
    key = ProductKey("harbour", "noon", "irradiance")
    trailer = [
        v.split()[0] for k, v in vcskit_trailers(bare, c) if k == "Bakefarm-Inputs-Hash" and v.endswith(str(key))
    ]
    assert trailer == [plain.current(git(plain_bare, "rev-parse", "main"), key).inputs_hash]

    # the same again: the pointers equal the tree's, nothing new
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=run_env)
    assert r.returncode == 0, r.stderr
    assert farm_commits(bare) == [c]


def vcskit_trailers(bare: Path, commit: str):
    from bakefarm.vcs.repo import parse_trailers

    return parse_trailers(vcskit.message(bare, commit))


def test_a_down_lfs_server_stops_the_check_in_before_the_branch_moves(tmp_path, server):
    bare, work, env = lfs_remote(tmp_path, server.url())
    w = Watcher(config_for(tmp_path, "file://" + str(bare), lfs_url=farm_url(server)), FakeBackend())
    w.run_until_idle(30)
    (first,) = farm_commits(bare)
    git(work, "pull", "-q", "--no-rebase", "origin", "main", env=env)  # the farm's check-in (pointers smudged)
    head = git(bare, "rev-parse", "main")

    vcskit.set_sun(work, "harbour", "noon", 120.0)
    git(work, "commit", "-q", "-am", "turn the sun")
    git(work, "push", "-q", "origin", "main", env=env)
    port = server.port
    server.stop()
    with pytest.raises(TimeoutError):
        w.run_until_idle(3)
    errors = [e["msg"] for e in w.snapshot()["events"] if e.get("event") == "vcs_checkin_error"]
    assert errors and f"LFS server http://127.0.0.1:{port}/studio/assets.git/info/lfs" in errors[-1]
    assert FARM[1] not in json.dumps(w.snapshot())
    assert farm_commits(bare) == [first] and git(bare, "rev-list", "-1", "main") != head  # the artist's commit only

    again = lfskit.start_server(server.storage.parent, dict([ARTIST, FARM]), port=port)
    try:
        w.run_until_idle(30)
        second = farm_commits(bare)[-1]
        assert second != first
        noon = parse_pointer(git_bytes(bare, f"{second}:baked/harbour/noon/irradiance.exr"))
        assert again.objects()[noon.oid] == noon.size
    finally:
        again.stop()


def test_a_local_repository_keeps_its_objects_in_its_own_lfs_folder(tmp_path):
    """Local mode (the repository used in place): artists push with git-lfs's standalone file
    transfer into <repo>/lfs/objects; the farm reads from there and stores its objects there."""
    bare, work, env = lfs_remote(tmp_path, None)
    store = bare / "lfs" / "objects"
    assert any(store.rglob("*")), "git-lfs put no object into the bare repository"
    w = Watcher(config_for(tmp_path, str(bare)), FakeBackend())
    w.run_until_idle(30)
    (c,) = farm_commits(bare)
    ao = parse_pointer(git_bytes(bare, f"{c}:baked/harbour/ao.exr"))
    assert ao is not None and (store / ao.oid[:2] / ao.oid[2:4] / ao.oid).read_bytes().startswith(b"EXR ")
    git(work, "pull", "-q", "--no-rebase", "origin", "main", env=env)
    assert (work / "baked/harbour/ao.exr").read_bytes().startswith(b"EXR ")  # git-lfs smudged it
    # a region bake's base texture is read through LFS too
    from bakefarm.farm.region_plan import _read_base

    assert _read_base(AssetRepo(config_for(tmp_path, str(bare))), c, "baked/harbour/ao.exr").startswith(b"EXR ")


def test_a_pointer_without_its_object_names_the_file_and_the_server(tmp_path, server):
    bare, work, env = lfs_remote(tmp_path, server.url())
    missing = pointer_of(b"never pushed")
    (work / "zones/harbour/geometry/extra.glb").write_bytes(missing.text())  # a pointer by hand: no object
    git(work, "add", "zones/harbour/geometry/extra.glb")  # git-lfs keeps a pointer as it is
    git(work, "commit", "-q", "-m", "a pointer whose object was never pushed")
    git(work, "push", "-q", "--no-verify", "origin", "main", env=env)  # no pre-push hook: no upload
    cfg = config_for(tmp_path, "file://" + str(bare), lfs_url=farm_url(server))
    repo = AssetRepo(cfg)
    repo.fetch()
    with pytest.raises(LfsError) as e:
        Planner(repo, cfg).materialise(repo.head(), "harbour")
    text = str(e.value)
    assert "zones/harbour/geometry/extra.glb" in text and missing.oid[:12] in text
    assert f"127.0.0.1:{server.port}/studio/assets.git/info/lfs" in text and FARM[1] not in text
