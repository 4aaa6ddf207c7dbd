"""Pushing ahead (bakefarm.vcs.staging): a ready product's objects go to the remote under
refs/bakefarm/staging/<bake> while the rest of its commit bakes, the check-in's push leaves them
out and deletes those refs as the branch moves.  Real bare remotes (a pre-receive hook records
what each push brought: the objects git receive-pack holds in quarantine until the hook accepts
them), real concurrent pushers; bakes faked as in test_vcs (results are bytes of the inputs hash).
"""

from __future__ import annotations

import subprocess
import threading
from pathlib import Path

import lfskit
import pytest
import vcskit
from test_vcs import FakeBackend, farm_commits, git_bytes, mirror_watcher
from test_vcs_lfs import FARM, farm_url, lfs_remote
from vcskit import commit_all, git, pull

from bakefarm.vcs.config import ConfigError, VcsConfig
from bakefarm.vcs.lfs import parse_pointer
from bakefarm.vcs.staging import STAGING_PREFIX, Stager, staging_ref

HOOK = """#!/bin/sh
# what this push brought: its ref updates, then every object it sent (unpacked loose, quarantined)
# (a push that only deletes refs brings no objects, and has no quarantine)
{{ echo "== push"; cat; test -n "$GIT_QUARANTINE_PATH" && find "$GIT_QUARANTINE_PATH" -type f; }} >> {log}
exit 0
"""


@pytest.fixture
def remote(tmp_path):
    """(bare remote, working clone) with one zone "harbour" (noon + dusk: 4 products)."""
    return vcskit.make_remote(tmp_path, zones=("harbour",))


def record_pushes(bare: Path):
    """Install the recording hook; returns a reader: [(ref update lines, object ids)] per push."""
    log = bare.parent / "pushes.log"
    hook = bare / "hooks" / "pre-receive"
    hook.write_text(HOOK.format(log=log))
    hook.chmod(0o755)
    git(bare, "config", "receive.unpackLimit", "1000000")  # objects unpacked loose: one file each

    def read() -> list[tuple[list[str], set[str]]]:
        out: list[tuple[list[str], set[str]]] = []
        for line in log.read_text().splitlines() if log.exists() else []:
            if line == "== push":
                out.append(([], set()))
            elif line.startswith("/"):
                p = Path(line)
                if len(p.parent.name) == 2 and len(p.name) == 38:
                    out[-1][1].add(p.parent.name + p.name)
            elif line.strip():
                out[-1][0].append(line)
        return out

    return read


def staging_refs(bare: Path) -> dict[str, str]:
    """Staging ref -> object type on the remote."""
    text = git(bare, "for-each-ref", "--format=%(refname) %(objecttype)", STAGING_PREFIX)
    return dict(line.split() for line in text.splitlines())


def blobs(repo: Path, rev: str) -> set[str]:
    return {line.split()[2] for line in git(repo, "ls-tree", "-r", rev).splitlines()}


def is_ancestor(repo: Path, a: str, b: str) -> bool:
    return subprocess.run(["git", "merge-base", "--is-ancestor", a, b], cwd=repo).returncode == 0


def bake_of(be: FakeBackend, product: str) -> str:
    return next(h for h, b in be.bakes.items() if str(b["req"].key) == product)


@pytest.mark.parametrize("atomic", [True, False], ids=["atomic", "server-without-atomic"])
def test_a_staged_then_raced_check_in_loses_nothing_and_leaves_no_staging_ref(tmp_path, remote, atomic):
    bare, work = remote
    if not atomic:  # an old server: the refs are deleted by a second push after the branch moved
        git(bare, "config", "receive.advertiseAtomic", "false")
    pushes = record_pushes(bare)
    be = FakeBackend(auto=False)
    w = mirror_watcher(tmp_path, bare, be, group_wait_s=3600)
    w.step(fetch=True)
    first, second, *rest = list(be.bakes)
    be.finish(first)
    be.finish(second)
    w.step(fetch=False)
    # two products ready, two baking: the two are on the remote, the branch has not moved
    assert farm_commits(bare) == []
    assert staging_refs(bare) == {staging_ref(first): "tree", staging_ref(second): "tree"}
    staged = blobs(bare, staging_ref(first)) | blobs(bare, staging_ref(second))
    assert len(staged) == 4  # a texture and a preview each
    assert staged <= pushes()[-1][1], "the staging push carried them"

    racer = tmp_path / "racer"
    git(tmp_path, "clone", "-q", str(bare), str(racer))
    raced, seen = [], []

    def race(attempt, commit):
        seen.append(set(staging_refs(bare)))  # each attempt still has the objects ahead on the remote
        if attempt <= 2:  # a human push wins the race before each of the farm's first two attempts
            pull(racer)
            (racer / f"race{attempt}.txt").write_text(f"human {attempt}")
            raced.append(commit_all(racer, f"race {attempt}"))

    w.checkin.before_push = race
    be.finish()
    w.step(fetch=False)
    (c,) = farm_commits(bare)
    rec = w.snapshot()["checkins"][-1]
    assert rec["attempts"] == 3 and rec["rejections"] == 2
    assert seen == [{staging_ref(first), staging_ref(second)}] * 3
    # nothing lost: both human commits are on the branch, the farm's commit has the last as its parent
    assert git(bare, "rev-parse", f"{c}^") == raced[-1]
    assert all(is_ancestor(bare, h, "main") for h in raced)
    assert [git(bare, "show", f"main:race{i}.txt") for i in (1, 2)] == ["human 1", "human 2"]
    # no staging ref left; the staged files are on the branch, and its push did not send them again
    assert staging_refs(bare) == {}
    assert staged <= blobs(bare, "main")
    final = next(p for p in reversed(pushes()) if any(line.endswith(" refs/heads/main") and c in line
                                                       for line in p[0]))
    assert not staged & final[1]
    assert len(final[1] & blobs(bare, "main")) >= 4, "the two products baked last came with the commit"


def test_a_stale_or_killed_watchers_staging_refs_are_deleted_by_the_next_check_in(tmp_path, remote):
    bare, work = remote
    be = FakeBackend(auto=False)
    w = mirror_watcher(tmp_path, bare, be, group_wait_s=3600)
    w.step(fetch=True)
    noon, ao = bake_of(be, "harbour/noon/irradiance"), bake_of(be, "harbour/ao")
    be.finish(noon)
    be.finish(ao)
    w.step(fetch=False)
    assert set(staging_refs(bare)) == {staging_ref(noon), staging_ref(ao)}
    # the watcher is killed here; meanwhile a human makes the staged noon stale
    lit = work / "zones" / "harbour" / "lighting" / "noon.toml"
    lit.write_text(lit.read_text().replace("irradiance = 900.0", "irradiance = 800.0"))
    dimmer = commit_all(work, "dimmer noon")
    w2 = mirror_watcher(tmp_path, bare, be, group_wait_s=3600)
    be.finish()
    w2.step(fetch=False)
    (c,) = farm_commits(bare)
    assert git(bare, "rev-parse", f"{c}^") == dimmer
    assert w2.snapshot()["checkins"][-1]["stale"] == ["harbour/noon/irradiance"]
    assert staging_refs(bare) == {}, "the first check-in after the start deleted what no product holds"
    be.auto = True
    w2.run_until_idle(30)
    assert staging_refs(bare) == {} and len(farm_commits(bare)) == 2


def test_push_ahead_off_sends_everything_with_the_check_in(tmp_path, remote):
    bare, work = remote
    be = FakeBackend(auto=False)
    w = mirror_watcher(tmp_path, bare, be, group_wait_s=3600, push_ahead=False)
    w.step(fetch=True)
    be.finish(next(iter(be.bakes)))
    w.step(fetch=False)
    assert staging_refs(bare) == {}
    be.finish()
    w.step(fetch=False)
    assert len(farm_commits(bare)) == 1 and staging_refs(bare) == {}


def test_push_ahead_setting_from_the_environment(tmp_path):
    assert VcsConfig.from_env(tmp_path, {"BAKEFARM_VCS_REPO": "file:///x"}).push_ahead is True
    assert VcsConfig.from_env(tmp_path, {"BAKEFARM_VCS_REPO": "file:///x", "BAKEFARM_VCS_PUSH_AHEAD": "0"}) \
        .push_ahead is False
    with pytest.raises(ConfigError, match="BAKEFARM_VCS_PUSH_AHEAD: 'maybe' is not a valid boolean"):
        VcsConfig.from_env(tmp_path, {"BAKEFARM_VCS_REPO": "file:///x", "BAKEFARM_VCS_PUSH_AHEAD": "maybe"})


def test_lfs_objects_are_on_the_server_before_a_staging_ref_names_their_pointers(tmp_path):
    server = lfskit.start_server(tmp_path / "giftless", dict([("ada", "ada-lfs-secret"), FARM]))
    try:
        bare, work, env = lfs_remote(tmp_path, server.url())
        be = FakeBackend(auto=False)
        w = mirror_watcher(tmp_path, bare, be, group_wait_s=3600, lfs_url=farm_url(server))
        w.step(fetch=True)
        noon = bake_of(be, "harbour/noon/irradiance")
        be.finish(noon)
        w.step(fetch=False)
        assert staging_refs(bare) == {staging_ref(noon): "tree"}
        pointer = parse_pointer(git_bytes(bare, f"{staging_ref(noon)}:baked/harbour/noon/irradiance.exr"))
        assert pointer is not None and server.objects().get(pointer.oid) == pointer.size
        staged_pointer = git(bare, "rev-parse", f"{staging_ref(noon)}:baked/harbour/noon/irradiance.exr")
        be.finish()
        w.step(fetch=False)
        (c,) = farm_commits(bare)
        assert staging_refs(bare) == {}
        assert git(bare, "rev-parse", f"{c}:baked/harbour/noon/irradiance.exr") == staged_pointer
        for path in ("baked/harbour/noon/irradiance.exr", "baked/harbour/ao.exr"):
            p = parse_pointer(git_bytes(bare, f"main:{path}"))
            assert p is not None and server.objects().get(p.oid) == p.size
    finally:
        server.stop()


def test_the_stager_thread_is_waited_for_by_the_check_in_and_never_stages_after_it(tmp_path, remote):
    bare, work = remote
    w = mirror_watcher(tmp_path, bare, FakeBackend())
    w.repo.fetch()
    started, release, fetched = threading.Event(), threading.Event(), []

    def fetch(k, handle):
        fetched.append(k)
        if k == "slow":
            started.set()
            assert release.wait(30)
        return "baked/harbour", {f"{k}.exr": k.encode()}

    stager = Stager(w.checkin.staging, fetch)
    try:
        stager.put([("slow", "b1", False)])
        assert started.wait(30)
        stager.put([("queued", "b2", False)])
        assert stager.settle({"queued"}) == {}, "not started: taken out, the check-in fetches it"
        out: dict = {}
        waiter = threading.Thread(target=lambda: out.update(stager.settle({"slow"})))
        waiter.start()
        waiter.join(0.5)
        assert waiter.is_alive(), "the check-in waits for a product being staged"
        release.set()
        waiter.join(30)
        assert list(out) == ["slow"] and out["slow"].files == {"slow.exr": b"slow"} and out["slow"].ref is None
        stager.stop()
        assert "queued" not in fetched
    finally:
        release.set()
        stager.stop()


def test_large_blobs_go_into_the_mirror_stored_and_reach_the_remote_byte_for_byte(tmp_path, remote):
    """The mirror writes a texture-sized blob as a loose object whose zlib stream is stored
    (level 0: the bytes are compressed already) and the farm's push packs at level 0: the same
    object id, the same bytes in the remote, and git fsck is content with both repositories."""
    import os
    import zlib

    from test_vcs import config_for

    from bakefarm.vcs.repo import STORED_LOOSE_BYTES, AssetRepo

    bare, _ = remote
    repo = AssetRepo(config_for(tmp_path, "file://" + str(bare)))
    head = repo.fetch()
    big, small = os.urandom(STORED_LOOSE_BYTES + 12345), b"a small manifest\n"
    commit = repo.make_commit(head, {"baked/harbour/ao.exr": big, "baked/harbour/manifest.json": small}, "farm\n")
    tree = repo.tree_of(commit)
    big_id = repo.entry_id(tree, "baked/harbour/ao.exr")
    loose = repo.path / "objects" / big_id[:2] / big_id[2:]
    raw = loose.read_bytes()
    assert zlib.decompress(raw) == b"blob %d\0" % len(big) + big
    assert len(raw) > len(big)  # stored: no deflate of data that does not shrink
    assert repo.blob_bytes(big_id) == big
    assert repo.update_branch(commit, head) == []
    assert git_bytes(bare, "main:baked/harbour/ao.exr") == big
    assert git_bytes(bare, "main:baked/harbour/manifest.json") == small
    for r in (repo.path, bare):
        assert subprocess.run(["git", "--git-dir", str(r), "fsck", "--full", "--strict"], capture_output=True,
                              text=True).returncode == 0
    assert repo.blob(big) == repo.repo.get(big_id).id  # present: not written again
