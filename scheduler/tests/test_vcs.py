"""bakefarm.vcs without the farm: planning rules, walks, check-in, push retries, webhooks.

Real git repositories (a bare "remote" and clones, made with the git CLI) in temp dirs; bakes
are faked (a result's bytes are a function of its inputs hash) so that the tests can decide
when a bake finishes.  The farm-level acceptance tests are tests/farm/test_vcs_farm.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import vcskit
from vcskit import FARM_EMAIL, FARM_NAME, commit_all, git, pull

from bakefarm.vcs import webhooks as wh
from bakefarm.vcs.backend import BakeStatus
from bakefarm.vcs.changes import Planner, ProductKey, is_farm_commit
from bakefarm.vcs.checkin import ProductResult
from bakefarm.vcs.config import ConfigError, VcsConfig
from bakefarm.vcs.repo import AssetRepo, PushRejected, RepoError, parse_trailers
from bakefarm.vcs.watcher import Watcher

REPO = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- helpers


class FakeBackend:
    """Bakes that finish when told to (``auto``: at once); results are bytes of the inputs hash."""

    def __init__(self, auto: bool = True):
        self.auto = auto
        self.bakes: dict[str, dict] = {}
        self.submitted: list[str] = []
        self.superseded: list[str] = []
        self.failures: list[dict] = []
        self.done_hashes: dict[str, str] = {}

    def cached(self, req):
        return self.done_hashes.get(req.inputs_hash)

    def submit(self, req):
        h = f"bake{len(self.bakes)}"
        self.bakes[h] = {"req": req, "state": "running"}
        self.submitted.append(str(req.key))
        if self.auto:
            self.finish(h)
        return h

    def finish(self, handle=None, state="done", message=""):
        for h, b in self.bakes.items():
            if (handle is None or h == handle) and b["state"] == "running":
                b["state"], b["message"] = state, message
                if state == "done":
                    self.done_hashes[b["req"].inputs_hash] = h

    def status(self, handle):
        b = self.bakes[handle]
        return BakeStatus(b["state"], b.get("message", ""))

    def supersede(self, handle, by):
        self.superseded.append(handle)
        if self.bakes[handle]["state"] == "running":
            self.bakes[handle]["state"] = "cancelled"

    def fetch_result(self, handle, dest):
        req = self.bakes[handle]["req"]
        dest.mkdir(parents=True, exist_ok=True)
        name = {"irradiance": "irradiance.exr", "ao": "ao.exr", "height": "height.exr"}[req.key.product]
        (dest / name).write_bytes(b"EXR " + req.inputs_hash.encode())
        (dest / "previews").mkdir(exist_ok=True)
        (dest / "previews" / f"{req.key.product}_contact.png").write_bytes(b"PNG " + req.inputs_hash.encode())
        return dest

    def report_failure(self, req, key, commit, message):
        self.failures.append({"key": str(key), "commit": commit, "message": message})
        return None


def config_for(tmp: Path, repo: str, **kw) -> VcsConfig:
    kw.setdefault("author_name", FARM_NAME)
    kw.setdefault("author_email", FARM_EMAIL)
    kw.setdefault("push_backoff_s", 0.0)
    return VcsConfig.for_data_dir(tmp / "farm", repo, **kw)


@pytest.fixture
def remote(tmp_path):
    """(bare remote, working clone) with one zone "harbour" (noon + dusk)."""
    return vcskit.make_remote(tmp_path, zones=("harbour",))


def mirror_watcher(tmp_path, remote_path, backend=None, **kw) -> Watcher:
    cfg = config_for(tmp_path, "file://" + str(remote_path), **kw)
    return Watcher(cfg, backend or FakeBackend())


def farm_commits(remote_path: Path, since: str | None = None) -> list[str]:
    rng = f"{since}..main" if since else "main"
    return [c for c in git(remote_path, "rev-list", "--first-parent", "--reverse", rng).splitlines()
            if git(remote_path, "log", "-1", "--format=%ae", c) == FARM_EMAIL]


def keys_of(plan) -> set[str]:
    return {str(k) for k in plan.products}


# --------------------------------------------------------------------------- planning rules


ZONE_EDITS = [
    # (what, edit of zone.toml text, affected products)
    ("resolution", lambda t: t.replace("resolution = 32", "resolution = 16"), "all"),
    ("bounds", lambda t: t.replace("x1 = 16.0", "x1 = 20.0"), "all"),
    ("seed", lambda t: t.replace("seed = 7", "seed = 8"), "all"),
    ("min_valid_fraction", lambda t: t.replace("min_valid_fraction = 0.05", "min_valid_fraction = 0.1"), "all"),
    ("datum", lambda t: t.replace("origin = [84600.0, 447000.0, 0.0]", "origin = [84601.0, 447000.0, 0.0]"), "all"),
    ("final samples", lambda t: t.replace("samples = 64", "samples = 32"), "all"),
    ("levels", lambda t: t.replace("levels = [1.0, 3.0, 6.0]", "levels = [1.0, 3.0, 7.0]"), "irradiance+ao"),
    ("ao_radius", lambda t: t.replace("ao_radius = 5.0", "ao_radius = 6.0"), "ao"),
    ("max_bounces", lambda t: t.replace("max_bounces = 16", "max_bounces = 8"), "irradiance"),
    ("include_direct", lambda t: t.replace("include_direct = false", "include_direct = true"), "irradiance"),
    ("tile_size", lambda t: t.replace("tile_size = 16", "tile_size = 8"), "none"),
    ("preview samples", lambda t: t.replace("samples = 4", "samples = 2"), "none"),
    ("a comment", lambda t: "# the harbour\n" + t, "none"),
    ("a default written out", lambda t: t.replace("include_direct = false\n", ""), "none"),
]
EXPECT = {
    "all": {"harbour/noon/irradiance", "harbour/dusk/irradiance", "harbour/ao", "harbour/height"},
    "irradiance+ao": {"harbour/noon/irradiance", "harbour/dusk/irradiance", "harbour/ao"},
    "irradiance": {"harbour/noon/irradiance", "harbour/dusk/irradiance"},
    "ao": {"harbour/ao"},
    "none": set(),
}


def test_zone_settings_affect_exactly_the_products_they_change(tmp_path, remote):
    bare, work = remote
    cfg = config_for(tmp_path, str(bare))  # local mode: read in place
    repo = AssetRepo(cfg)
    planner = Planner(repo, cfg)
    base = repo.head()
    zt = work / "zones" / "harbour" / "zone.toml"
    original = zt.read_text()
    for what, edit, expected in ZONE_EDITS:
        zt.write_text(edit(original))
        assert zt.read_text() != original, what
        sha = commit_all(work, f"zone.toml: {what}")
        plan = planner.plan_diff(base, sha)
        assert keys_of(plan) == EXPECT[expected], what
        assert all(st.ok for st in plan.products.values()), what
        zt.write_text(original)
        base = commit_all(work, f"back: {what}")
        assert planner.plan_diff(sha, base).products.keys() == plan.products.keys(), what


def test_paths_to_products(tmp_path, remote):
    bare, work = remote
    cfg = config_for(tmp_path, str(bare))
    repo = AssetRepo(cfg)
    planner = Planner(repo, cfg)
    z = work / "zones" / "harbour"

    def step(message, change):
        old = git(work, "rev-parse", "HEAD")
        change()
        new = commit_all(work, message)
        return planner.plan_diff(old, new)

    p = step("geometry", lambda: vcskit.move_ground(work, "harbour", 0.5))
    assert keys_of(p) == EXPECT["all"] and not p.removed
    p = step("noon", lambda: vcskit.set_sun(work, "harbour", "noon", 90.0))
    assert keys_of(p) == {"harbour/noon/irradiance"}
    p = step("sky map of dusk", lambda: vcskit.zonekit.write_exr(z / "sky" / "dusk.exr",
                                                                 __import__("numpy").full((8, 16, 3), 0.7, "float32")))
    assert keys_of(p) == {"harbour/dusk/irradiance"}
    p = step("outside the zones", lambda: (work / "README.md").write_text("changed\n"))
    assert p.empty
    p = step("a file no product reads", lambda: (z / "notes.txt").write_text("todo\n"))
    assert p.empty
    p = step("a new time of day", lambda: (z / "lighting" / "dawn.toml").write_text(vcskit.zonekit.NOON_TOML))
    assert keys_of(p) == {"harbour/dawn/irradiance"}
    p = step("a new zone", lambda: vcskit.zonekit.make_zone(work, "quay"))
    assert keys_of(p) == {"quay/noon/irradiance", "quay/dusk/irradiance", "quay/ao", "quay/height"}
    p = step("delete a time of day", lambda: (z / "lighting" / "dawn.toml").unlink())
    assert p.products == {} and p.removed == ["baked/harbour/dawn"]
    p = step("delete a zone", lambda: git(work, "rm", "-q", "-r", "zones/quay"))
    assert p.products == {} and p.removed == ["baked/quay"]
    # a rename is a delete plus a new zone
    p = step("rename a zone", lambda: git(work, "mv", "zones/harbour", "zones/port"))
    assert keys_of(p) == {"port/noon/irradiance", "port/dusk/irradiance", "port/ao", "port/height"}
    assert p.removed == ["baked/harbour"]


def test_bad_input_is_a_failed_product_with_the_validators_message(tmp_path, remote):
    bare, work = remote
    cfg = config_for(tmp_path, str(bare))
    planner = Planner(AssetRepo(cfg), cfg)
    old = git(work, "rev-parse", "HEAD")
    lit = work / "zones" / "harbour" / "lighting" / "noon.toml"
    lit.write_text(lit.read_text().replace("elevation = 35.0", "elevation = 135.0"))
    new = commit_all(work, "bad elevation")
    plan = planner.plan_diff(old, new)
    (st,) = plan.products.values()
    assert not st.ok and st.error.startswith("zones/harbour/lighting/noon.toml: field 'sun.elevation'")
    old = new
    (work / "zones" / "harbour" / "geometry" / "ground.glb").write_bytes(b"glTF\x02\x00\x00\x00")
    new = commit_all(work, "broken glb")
    plan = planner.plan_diff(old, new)
    assert keys_of(plan) == EXPECT["all"]  # noon was broken already, now for another reason
    assert all("zones/harbour/geometry/ground.glb" in st.error for st in plan.products.values())


def test_inputs_hash_is_stable_and_names_what_it_covers(tmp_path, remote):
    bare, work = remote
    cfg = config_for(tmp_path, str(bare))
    a = Planner(AssetRepo(cfg), cfg).zone_products(git(work, "rev-parse", "HEAD"), "harbour")
    b = Planner(AssetRepo(cfg), cfg).zone_products(git(work, "rev-parse", "HEAD"), "harbour")
    assert {k: s.inputs_hash for k, s in a.items()} == {k: s.inputs_hash for k, s in b.items()}
    noon = a[ProductKey("harbour", "noon", "irradiance")].doc
    assert noon["baker_version"] and noon["lighting"] and noon["geometry"] and noon["settings"]["samples"] == 64
    height = a[ProductKey("harbour", None, "height")].doc
    assert "levels" not in height["settings"] and "lighting" not in height
    # another baker version is another hash
    c = Planner(AssetRepo(cfg), cfg.with_(baker_version="9.9")).zone_products(git(work, "rev-parse", "HEAD"), "harbour")
    assert not set(s.inputs_hash for s in a.values()) & set(s.inputs_hash for s in c.values())


def test_farm_commits_need_identity_and_trailer(tmp_path, remote):
    bare, work = remote
    cfg = config_for(tmp_path, str(bare))
    repo = AssetRepo(cfg)
    farm_env = {"GIT_AUTHOR_NAME": FARM_NAME, "GIT_AUTHOR_EMAIL": FARM_EMAIL,
                "GIT_COMMITTER_NAME": FARM_NAME, "GIT_COMMITTER_EMAIL": FARM_EMAIL}
    cases = []
    for env, msg, expect in (
        (farm_env, "bake\n\nBakefarm-Source-Commit: " + "a" * 40, True),
        (farm_env, "looks like the farm but has no trailer", False),
        ({}, "human with a copied trailer\n\nBakefarm-Source-Commit: " + "a" * 40, False),
        ({**farm_env, "GIT_COMMITTER_EMAIL": "ada@example.com"}, "x\n\nBakefarm-Source-Commit: " + "a" * 40, False),
    ):
        git(work, "commit", "-q", "--allow-empty", "-m", msg, env=env)
        git(work, "push", "-q", "origin", "main")
        cases.append((git(work, "rev-parse", "HEAD"), expect))
    for sha, expect in cases:
        assert is_farm_commit(repo.commit(sha), cfg) is expect, vcskit.message(work, sha)


def test_parse_trailers():
    m = ("subject\n\nbody text\n\n"
         "Bakefarm-Source-Commit: abc\nBakefarm-Inputs-Hash: h1 a/b\nBakefarm-Inputs-Hash: h2 c/d\n")
    assert parse_trailers(m) == [("Bakefarm-Source-Commit", "abc"), ("Bakefarm-Inputs-Hash", "h1 a/b"),
                                 ("Bakefarm-Inputs-Hash", "h2 c/d")]
    assert parse_trailers("just a subject") == []
    assert parse_trailers("subject\n\nnot: a trailer block because\nthis line is prose") == []


def test_config_validation(tmp_path):
    with pytest.raises(ConfigError, match="branch"):
        VcsConfig(repo="x", branch="bad..name")
    with pytest.raises(ConfigError, match="baked_dir"):
        VcsConfig(repo="x", baked_dir="../up")
    with pytest.raises(ConfigError, match="contain"):
        VcsConfig(repo="x", baked_dir="zones/baked")
    cfg = VcsConfig.from_env(tmp_path, {"BAKEFARM_VCS_REPO": "https://git.example.com/a/b.git",
                                        "BAKEFARM_VCS_BRANCH": "release", "BAKEFARM_VCS_SAMPLES": "8"})
    assert cfg.is_url and cfg.branch == "release" and cfg.samples == 8
    assert cfg.mirror_dir == tmp_path.absolute() / "vcs" / "mirror.git"
    assert VcsConfig.from_env(tmp_path, {}) is None
    with pytest.raises(ConfigError, match="BAKEFARM_VCS_SAMPLES"):
        VcsConfig.from_env(tmp_path, {"BAKEFARM_VCS_REPO": "x", "BAKEFARM_VCS_SAMPLES": "many"})


# --------------------------------------------------------------------------- walks


def test_first_parent_walk_in_order_skips_side_branches_and_survives_force_push(tmp_path, remote):
    bare, work = remote
    cfg = config_for(tmp_path, "file://" + str(bare))
    repo = AssetRepo(cfg)
    last = repo.fetch()
    shas = []
    for i in range(3):
        (work / f"f{i}").write_text(str(i))
        shas.append(commit_all(work, f"c{i}", push=False))
    git(work, "push", "-q", "origin", "main")
    walk = repo.first_parent_walk(last, repo.fetch())
    assert walk.commits == shas and walk.base == last and not walk.replan
    # an artist commits locally, the farm pushes meanwhile, the artist merges (origin becomes 2nd parent)
    other = tmp_path / "other"
    git(tmp_path, "clone", "-q", str(bare), str(other))
    (other / "remote.txt").write_text("x")
    theirs = commit_all(other, "pushed meanwhile")
    last = repo.fetch()
    assert last == theirs
    (work / "local.txt").write_text("y")
    mine = commit_all(work, "local work", push=False)
    git(work, "pull", "-q", "--no-rebase", "origin", "main")
    git(work, "push", "-q", "origin", "main")
    merge = git(work, "rev-parse", "HEAD")
    walk = repo.first_parent_walk(last, repo.fetch())
    assert walk.commits == [mine, merge] and walk.base == theirs
    assert Planner(repo, cfg).plan_diff(walk.base, mine).empty
    # a force-push that drops the last processed commit: plan from the tree, say why
    last = repo.fetch()
    git(work, "reset", "-q", "--hard", shas[0])
    (work / "rewritten.txt").write_text("z")
    commit_all(work, "rewritten history", push=False)
    git(work, "push", "-q", "--force", "origin", "main")
    walk = repo.first_parent_walk(last, repo.fetch())
    assert walk.replan and "no longer contains" in walk.why
    assert repo.first_parent_walk(None, repo.head()).replan
    assert repo.first_parent_walk("0" * 40, repo.head()).replan


def test_watcher_replans_after_a_force_push_and_logs_it(tmp_path, remote, caplog):
    bare, work = remote
    be = FakeBackend()
    w = mirror_watcher(tmp_path, bare, be)
    w.run_until_idle(30)
    assert len(farm_commits(bare)) == 1
    pull(work)
    keep = git(work, "rev-parse", "HEAD")
    vcskit.set_sun(work, "harbour", "noon", 50.0)
    commit_all(work, "sun")
    w.run_until_idle(30)
    assert len(farm_commits(bare)) == 2
    # someone force-pushes the branch back (dropping the sun change and its check-in)
    git(work, "reset", "-q", "--hard", keep)
    (work / "other.txt").write_text("o")
    commit_all(work, "other", push=False)
    git(work, "push", "-q", "--force", "origin", "main")
    caplog.set_level("INFO", logger="bakefarm.vcs")
    n = len(be.submitted)
    w.run_until_idle(30)
    assert any("force-push" in r.getMessage() and "re-planning from the tree" in r.getMessage() for r in caplog.records)
    # the tree still has the check-in of the original sun: nothing to bake, nothing to commit
    assert be.submitted[n:] == []
    assert git(bare, "log", "-1", "--format=%s", "main") == "other"


# --------------------------------------------------------------------------- check-in


def test_checkin_trailers_files_and_no_second_commit(tmp_path, remote):
    bare, work = remote
    w = mirror_watcher(tmp_path, bare)
    w.run_until_idle(30)
    (c,) = farm_commits(bare)
    src = git(bare, "rev-parse", f"{c}^")
    t = parse_trailers(vcskit.message(bare, c))
    assert t[0] == ("Bakefarm-Source-Commit", src)
    hashes = dict(reversed(v.split()) for k, v in t if k == "Bakefarm-Inputs-Hash")
    assert set(hashes) == EXPECT["all"]
    assert vcskit.changed_files(bare, c) == sorted([
        "baked/harbour/ao.exr", "baked/harbour/ao_contact.png", "baked/harbour/height.exr",
        "baked/harbour/height_contact.png", "baked/harbour/manifest.json",
        "baked/harbour/dusk/irradiance.exr", "baked/harbour/dusk/irradiance_contact.png",
        "baked/harbour/dusk/manifest.json",
        "baked/harbour/noon/irradiance.exr", "baked/harbour/noon/irradiance_contact.png",
        "baked/harbour/noon/manifest.json"])
    m = json.loads(git(bare, "show", f"{c}:baked/harbour/manifest.json"))
    assert m["schema"] == "bakefarm.baked/1" and m["zone"] == "harbour" and m["tod"] is None
    assert set(m["products"]) == {"ao", "height"}
    assert m["products"]["ao"]["inputs_hash"] == hashes["harbour/ao"]
    assert m["products"]["ao"]["source_commit"] == src
    assert set(m["products"]["ao"]["files"]) == {"ao.exr", "ao_contact.png"}
    # again, and with a fresh state: nothing new
    w.run_until_idle(30)
    w2 = Watcher(w.config.with_(state_path=tmp_path / "other-state.json"), FakeBackend())
    w2.run_until_idle(30)
    assert farm_commits(bare) == [c]
    assert git(bare, "rev-parse", "main") == c


def test_bytes_equal_to_the_tree_are_not_committed(tmp_path, remote):
    bare, work = remote
    w = mirror_watcher(tmp_path, bare)
    w.run_until_idle(30)
    head = git(bare, "rev-parse", "main")
    key = ProductKey("harbour", "noon", "irradiance")
    manifest = w.planner.baked_manifest(head, key)["products"]["irradiance"]
    files = {name: git_bytes(bare, f"main:baked/harbour/noon/{name}") for name in manifest["files"]}
    # same bytes, another inputs hash (a baker upgrade that changes nothing, say)
    out = w.checkin.run(head, [ProductResult(key, w.planner.current(head, key).inputs_hash, head, files)])
    assert out.commit is None and out.unchanged == [key]
    assert git(bare, "rev-parse", "main") == head


def git_bytes(repo: Path, spec: str) -> bytes:
    return subprocess.run(["git", "cat-file", "blob", spec], cwd=repo, capture_output=True, check=True).stdout


def test_branch_moved_commit_on_new_head_or_drop_stale(tmp_path, remote):
    bare, work = remote
    be = FakeBackend(auto=False)
    w = mirror_watcher(tmp_path, bare, be)
    w.step(fetch=True)
    assert len(be.submitted) == 4
    # while the first bakes run: a human commit that touches nothing, and one that changes noon
    (work / "unrelated.txt").write_text("u")
    human = commit_all(work, "unrelated")
    lit = work / "zones" / "harbour" / "lighting" / "noon.toml"
    lit.write_text(lit.read_text().replace("irradiance = 900.0", "irradiance = 800.0"))
    noon = commit_all(work, "dimmer noon")
    # the watcher has not fetched yet: the first noon result is stale at the head
    be.finish()
    w.step(fetch=False)
    (c1,) = farm_commits(bare)
    assert git(bare, "rev-parse", f"{c1}^") == noon, "committed on the new head"
    hashes = [v.split()[1] for k, v in parse_trailers(vcskit.message(bare, c1)) if k == "Bakefarm-Inputs-Hash"]
    assert set(hashes) == EXPECT["all"] - {"harbour/noon/irradiance"}
    snap = w.snapshot()
    assert snap["checkins"][-1]["stale"] == ["harbour/noon/irradiance"]
    # the next fetch plans the noon change; it bakes and is checked in
    be.auto = True
    w.run_until_idle(30)
    c1, c2 = farm_commits(bare)
    t = parse_trailers(vcskit.message(bare, c2))
    assert ("Bakefarm-Source-Commit", noon) in t
    assert [v.split()[1] for k, v in t if k == "Bakefarm-Inputs-Hash"] == ["harbour/noon/irradiance"]
    assert human in git(bare, "rev-list", "main").split()


def test_a_newer_commit_supersedes_a_bake_in_flight(tmp_path, remote):
    bare, work = remote
    be = FakeBackend()
    w = mirror_watcher(tmp_path, bare, be)
    w.run_until_idle(30)
    start = git(bare, "rev-parse", "main")
    pull(work)
    be.auto = False
    vcskit.set_sun(work, "harbour", "noon", 10.0)
    first = commit_all(work, "sun 10")
    w.step(fetch=True)
    (handle,) = [h for h, b in be.bakes.items() if b["state"] == "running"]
    vcskit.set_sun(work, "harbour", "noon", 20.0)
    second = commit_all(work, "sun 20")
    w.step(fetch=True)
    assert be.superseded == [handle] and be.bakes[handle]["state"] == "cancelled"
    be.finish()
    w.run_until_idle(30)
    (c,) = farm_commits(bare, start)
    t = parse_trailers(vcskit.message(bare, c))
    assert ("Bakefarm-Source-Commit", second) in t and ("Bakefarm-Source-Commit", first) not in t
    # a superseded bake that finished anyway is a cache: going back to sun 10 bakes nothing
    be.bakes[handle]["state"] = "running"
    be.finish(handle)
    vcskit.set_sun(work, "harbour", "noon", 10.0)
    pull(work)
    commit_all(work, "sun 10 again")
    n = len(be.submitted)
    w.run_until_idle(30)
    assert be.submitted[n:] == []
    assert len(farm_commits(bare, start)) == 2


def test_products_of_one_commit_are_checked_in_together(tmp_path, remote):
    bare, work = remote
    be = FakeBackend(auto=False)
    w = mirror_watcher(tmp_path, bare, be, group_wait_s=3600)
    w.step(fetch=True)
    handles = list(be.bakes)
    be.finish(handles[0])
    be.finish(handles[1])
    w.step(fetch=False)
    assert farm_commits(bare) == [], "waits for the rest of its source commit"
    be.finish(handles[2])
    be.finish(handles[3], state="failed", message="worker exploded")
    w.step(fetch=False)
    (c,) = farm_commits(bare)
    assert len([1 for k, _ in parse_trailers(vcskit.message(bare, c)) if k == "Bakefarm-Inputs-Hash"]) == 3
    assert any("worker exploded" in f["message"] for f in w.snapshot()["failures"])
    assert w.idle()


def test_group_wait_checks_in_what_is_done(tmp_path, remote):
    bare, work = remote
    be = FakeBackend(auto=False)
    w = mirror_watcher(tmp_path, bare, be, group_wait_s=0.0)
    w.step(fetch=True)
    be.finish(list(be.bakes)[0])
    w.step(fetch=False)
    assert len(farm_commits(bare)) == 1
    be.finish()
    w.step(fetch=False)
    assert len(farm_commits(bare)) == 2 and w.idle()


def test_rejected_push_is_retried_with_a_real_concurrent_pusher(tmp_path, remote):
    bare, work = remote
    w = mirror_watcher(tmp_path, bare)
    racer = tmp_path / "racer"
    git(tmp_path, "clone", "-q", str(bare), str(racer))
    raced = []

    def race(attempt, commit):
        if attempt <= 2:  # two pushes win the race before the farm's third attempt
            pull(racer)
            (racer / f"race{attempt}.txt").write_text("first")
            raced.append(commit_all(racer, f"race {attempt}"))

    w.checkin.before_push = race
    w.run_until_idle(30)
    (c,) = farm_commits(bare)
    assert git(bare, "rev-parse", f"{c}^") == raced[-1]
    rec = w.snapshot()["checkins"][-1]
    assert rec["attempts"] == 3 and rec["rejections"] == 2
    assert git(bare, "show", "main:race1.txt") == "first"


def test_push_that_keeps_failing_gives_up_and_retries_later(tmp_path, remote):
    bare, work = remote
    w = mirror_watcher(tmp_path, bare, push_attempts=2)
    racer = tmp_path / "racer"
    git(tmp_path, "clone", "-q", str(bare), str(racer))

    def always(attempt, commit):
        pull(racer)
        (racer / "r.txt").write_text(commit)
        commit_all(racer, "race")

    w.checkin.before_push = always
    w.step(fetch=True)
    assert farm_commits(bare) == [] and not w.idle()
    assert any(e["event"] == "vcs_checkin_error" for e in w.snapshot()["events"])
    w.checkin.before_push = None
    w.step(fetch=False)
    assert len(farm_commits(bare)) == 1 and w.idle()


class Killed(BaseException):
    """The watcher process dies here (nothing after it runs, nothing more is saved)."""


def test_a_check_in_pushed_just_before_a_kill_is_recognised_after_the_restart(tmp_path, remote):
    bare, work = remote
    be = FakeBackend(auto=False)
    w = mirror_watcher(tmp_path, bare, be)
    w.step(fetch=True)  # planned and submitted; the state on disk says "baking"
    src = git(bare, "rev-parse", "main")
    be.finish()
    real_run = w.checkin.run

    def run_then_die(*a, **kw):
        real_run(*a, **kw)  # the push lands on the remote ...
        raise Killed()  # ... and the watcher dies before recording it

    w.checkin.run = run_then_die
    with pytest.raises(Killed):
        w.step(fetch=False)
    (c,) = farm_commits(bare)
    assert json.loads(Path(w.config.state_path).read_text())["checkins"] == []
    # the restart: same state file, same farm (the bakes are still there)
    w2 = Watcher(w.config, be)
    w2.run_until_idle(30)
    assert farm_commits(bare) == [c], "no second check-in"
    rec = w2.snapshot()["checkins"][-1]
    assert rec["commit"] == c and rec["source_commit"] == src and rec["found_on_branch"]
    assert set(rec["products"]) == EXPECT["all"] and rec["unchanged"] == []
    msgs = [e["msg"] for e in w2.snapshot()["events"]]
    assert any(m.startswith(f"checked in {c[:12]} for {src[:12]}") and "found on main" in m for m in msgs), msgs
    assert not any("nothing to check in" in m for m in msgs)
    # a product whose bytes merely equal the tree's (no check-in of this source names it) is still
    # "nothing to check in"
    key = ProductKey("harbour", "noon", "irradiance")
    manifest = w2.planner.baked_manifest(c, key)["products"]["irradiance"]
    files = {name: git_bytes(bare, f"main:baked/harbour/noon/{name}") for name in manifest["files"]}
    out = w2.checkin.run(c, [ProductResult(key, w2.planner.current(c, key).inputs_hash, c, files)])
    assert out.commit is None and not out.found_on_branch and out.unchanged == [key]


def test_local_mode_commits_with_compare_and_swap(tmp_path, remote):
    bare, work = remote
    w = Watcher(config_for(tmp_path, str(bare)), FakeBackend())  # a path: used in place, no mirror
    assert not w.config.is_url
    w.run_until_idle(30)
    assert len(farm_commits(bare)) == 1
    head = git(bare, "rev-parse", "main")
    with pytest.raises(PushRejected):
        w.repo.update_branch(w.repo.make_commit(head, {"x": b"1"}, "m"), w.repo.first_parent(head))
    with pytest.raises(RepoError, match="not a descendant"):
        w.repo.update_branch(w.repo.first_parent(head), head)
    # a working copy with the branch checked out is refused (the farm would commit under it)
    with pytest.raises(RepoError, match="checked out"):
        AssetRepo(config_for(tmp_path, str(work)))


def test_deleted_zone_removal_only_checkin(tmp_path, remote):
    bare, work = remote
    vcskit.zonekit.make_zone(work, "quay")
    commit_all(work, "quay")
    w = mirror_watcher(tmp_path, bare)
    w.run_until_idle(30)
    pull(work)
    start = git(bare, "rev-parse", "main")
    git(work, "rm", "-q", "-r", "zones/quay")
    src = commit_all(work, "no more quay")
    w.run_until_idle(30)
    (c,) = farm_commits(bare, start)
    t = parse_trailers(vcskit.message(bare, c))
    assert ("Bakefarm-Source-Commit", src) in t and ("Bakefarm-Removed", "baked/quay") in t
    assert not [p for p in git(bare, "ls-tree", "-r", "--name-only", "main").splitlines() if "quay" in p]


# --------------------------------------------------------------------------- webhooks


HOOK_CFG = VcsConfig(repo="https://git.example.com/studio/assets.git", github_secret="s3cret",
                     gitea_secret="g1tea", gitlab_token="t0ken")


def _gh_body(ref="refs/heads/main", name="studio/assets", url="https://git.example.com/studio/assets.git"):
    return json.dumps({"ref": ref, "after": "a" * 40, "repository": {"full_name": name, "clone_url": url}}).encode()


def test_webhook_signatures():
    body = _gh_body()
    gh = {"X-GitHub-Event": "push", "X-Hub-Signature-256": wh.sign_github("s3cret", body)}
    assert wh.verify(gh, body, HOOK_CFG) == "github"
    ge = {"X-Gitea-Event": "push", "X-GitHub-Event": "push", "X-Gitea-Signature": wh.sign_gitea("g1tea", body)}
    assert wh.verify(ge, body, HOOK_CFG) == "gitea"
    assert wh.verify({**ge, "X-Gitea-Signature": wh.sign_gitea("g1tea", body).upper()}, body, HOOK_CFG) == "gitea"
    gl = {"X-Gitlab-Event": "Push Hook", "X-Gitlab-Token": "t0ken"}
    assert wh.verify(gl, body, HOOK_CFG) == "gitlab"
    refused = [
        ({"X-GitHub-Event": "push"}, "without X-Hub-Signature-256"),
        ({**gh, "X-Hub-Signature-256": wh.sign_github("wrong", body)}, "does not match"),
        ({**gh, "X-Hub-Signature-256": wh.sign_gitea("s3cret", body)}, "does not match"),  # no "sha256=" prefix
        ({"X-Gitea-Event": "push"}, "without X-Gitea-Signature"),
        ({**ge, "X-Gitea-Signature": "00" * 32}, "does not match"),
        ({"X-Gitlab-Event": "Push Hook"}, "without X-Gitlab-Token"),
        ({**gl, "X-Gitlab-Token": "t0ke"}, "wrong"),
        ({}, "not a GitHub, Gitea or GitLab"),
    ]
    for headers, why in refused:
        with pytest.raises(wh.WebhookRefused, match=why):
            wh.verify(headers, body, HOOK_CFG)
    with pytest.raises(wh.WebhookRefused, match="body"):
        wh.verify(gh, body + b"\n", HOOK_CFG)
    # a provider without a secret refuses everything, even a "signature" made with the empty secret
    nocfg = VcsConfig(repo=HOOK_CFG.repo)
    for headers in ({"X-GitHub-Event": "push", "X-Hub-Signature-256": wh.sign_github("", body)},
                    {"X-Gitlab-Event": "Push Hook", "X-Gitlab-Token": ""}):
        with pytest.raises(wh.WebhookRefused, match="not configured"):
            wh.verify(headers, body, nocfg)


def test_webhook_precheck_refuses_from_the_headers_and_delivery_ids():
    # what can be refused without the body is refused by precheck (the router reads nothing then)
    for headers, why in [({}, "not a GitHub"), ({"X-GitHub-Event": "push"}, "without X-Hub-Signature-256"),
                         ({"X-Gitea-Event": "push"}, "without X-Gitea-Signature"),
                         ({"X-Gitlab-Event": "Push Hook", "X-Gitlab-Token": "t0ke"}, "wrong")]:
        with pytest.raises(wh.WebhookRefused, match=why):
            wh.precheck(headers, HOOK_CFG)
    with pytest.raises(wh.WebhookRefused, match="not configured"):
        wh.precheck({"X-GitHub-Event": "push", "X-Hub-Signature-256": "sha256=00"}, VcsConfig(repo=HOOK_CFG.repo))
    # a signature header passes the precheck: only the body can refute it
    assert wh.precheck({"X-GitHub-Event": "push", "X-Hub-Signature-256": "sha256=00"}, HOOK_CFG) == "github"
    assert wh.delivery_id("github", {"X-GitHub-Delivery": "72d3162e"}) == "72d3162e"
    assert wh.delivery_id("gitea", {"X-Gitea-Delivery": "g-1", "X-GitHub-Delivery": "g-1"}) == "g-1"
    assert wh.delivery_id("gitlab", {"X-Gitlab-Event-UUID": "u-1"}) == "u-1"
    assert wh.delivery_id("github", {}) is None


def test_url_credentials_are_redacted_and_split():
    from bakefarm.vcs.config import redact, split_credentials

    assert redact("push to https://farm:s3cret@git.example.com/a.git: 403") == \
        "push to https://farm:***@git.example.com/a.git: 403"
    assert redact("https://ghp_token@github.com/a/b") == "https://***@github.com/a/b"
    assert redact("ssh://git@host/a.git and git@host:a.git") == "ssh://git@host/a.git and git@host:a.git"
    assert split_credentials("https://farm:p%40ss@h:8443/a.git") == ("https://h:8443/a.git", "farm", "p@ss")
    assert split_credentials("file:///srv/a.git") == ("file:///srv/a.git", None, None)
    assert VcsConfig(repo="https://u:pw@h/a.git").display_repo == "https://u:***@h/a.git"


def test_watcher_shows_no_url_credentials_in_errors_logs_or_state(tmp_path, caplog):
    import logging
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there: the fetch fails
    w = Watcher(config_for(tmp_path, f"https://farm:pa55word@127.0.0.1:{port}/studio/assets.git"), FakeBackend())
    caplog.set_level(logging.DEBUG, logger="bakefarm")
    with pytest.raises(RepoError) as ei:
        w.step(fetch=True)
    assert "pa55word" not in str(ei.value) and "farm:***@127.0.0.1" in str(ei.value)
    logging.getLogger("bakefarm.vcs").warning(f"step failed: {ei.value} (was {w.config.repo})")
    assert caplog.records and not [r for r in caplog.records if "pa55word" in r.getMessage()]
    w._save()
    assert "pa55word" not in Path(w.config.state_path).read_text()


def test_webhook_payload_matching():
    def match(body, provider="github", headers=None):
        h = headers or {"X-GitHub-Event": "push"}
        return wh.matches(wh.parse_push(provider, h, body), HOOK_CFG)

    assert match(_gh_body()) == (True, "")
    assert match(_gh_body(url="git@git.example.com:studio/assets.git", name="x/y"))[0]
    ok, why = match(_gh_body(ref="refs/heads/dev"))
    assert not ok and "refs/heads/dev" in why and "watches branch main" in why
    ok, why = match(_gh_body(name="other/repo", url="https://git.example.com/other/repo.git"))
    assert not ok and "other/repo" in why
    ok, why = match(_gh_body(), headers={"X-GitHub-Event": "ping"})
    assert not ok and "ping" in why
    gl = json.dumps({"object_kind": "push", "ref": "refs/heads/main", "after": "b" * 40,
                     "project": {"path_with_namespace": "studio/assets",
                                 "git_http_url": "https://git.example.com/studio/assets.git"}}).encode()
    assert match(gl, "gitlab", {"X-Gitlab-Event": "Push Hook"}) == (True, "")
    with pytest.raises(ValueError):
        wh.parse_push("github", {"X-GitHub-Event": "push"}, b"not json")


# --------------------------------------------------------------------------- queue additions


def test_supersede_bake_cancels_queued_jobs_and_lets_leased_ones_finish(tmp_path):
    from bakefarm.queue.db import make_engine, migrate
    from bakefarm.queue.machine import Farm

    engine = make_engine(tmp_path / "q.db")
    migrate(engine)
    farm = Farm(engine)
    jobs = [{"job_id": f"j{i}", "product": "height", "level": 0, "tile": {"width": 4, "height": 4}}
            for i in range(3)]
    bake = farm.create_bake(zone="z", tod=None, product="height", quality="final", source="commit",
                            jobs=jobs, key="k" * 64)
    wid, _ = farm.register_worker("w", "h", "v", 1)
    grant = farm.lease(wid)
    b = farm.supersede_bake(bake, "superseded by commit abc")
    assert b["state"] == "cancelled" and "superseded" in b["message"]
    states = sorted(j["state"] for j in farm.jobs(bake))
    assert states == ["cancelled", "cancelled", "leased"]
    assert farm.heartbeat(wid, grant.lease_id, 1, 4)[0] == "continue"
    assert farm.complete(wid, grant.lease_id, "e" * 64, 10)[0] == "created"  # its result is kept
    assert farm.find_bake("k" * 64) is None and farm.lease(wid) is None
    # nothing queued any more: the bake is left to finish (a cache for the same inputs)
    bake2 = farm.create_bake(zone="z", tod=None, product="height", quality="final", source="commit",
                             jobs=jobs[:1], key="m" * 64, assemble=False)
    g2 = farm.lease(wid)
    assert farm.supersede_bake(bake2, "superseded")["state"] == "running"
    farm.complete(wid, g2.lease_id, "f" * 64, 10)
    assert farm.bake(bake2)["state"] == "done" and farm.find_bake("m" * 64)["id"] == bake2
    # a product that does not validate: a failed bake with the message, no jobs
    fid = farm.record_failed_bake(zone="z", tod="noon", product="irradiance", quality="final", source="commit",
                                  source_ref="abc", message="zones/z/lighting/noon.toml: field 'sky': is required")
    row = farm.bake(fid)
    assert row["state"] == "failed" and "sky" in row["message"] and row["job_count"] == 0


# --------------------------------------------------------------------------- the CLI with real bakes


def _worker() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


def test_bakefarm_watch_local_once_bakes_and_checks_in(tmp_path, remote):
    bare, work = remote
    if not _worker().exists():  # a missing build is a failure, not a skip
        pytest.fail(f"the C++ worker is not built: {_worker()} (run make build)")
    env = {**os.environ, **vcskit.GIT_ENV}
    cmd = [sys.executable, "-m", "bakefarm.cli", "watch", "file://" + str(bare), "--local", "--once",
           "--samples", "4", "--threads", "2", "--data", str(tmp_path / "farm"), "--worker", str(_worker()),
           "--author-name", FARM_NAME, "--author-email", FARM_EMAIL, "--poll", "1"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)
    assert r.returncode == 0, r.stderr
    (c,) = farm_commits(bare)
    assert r.stdout.split()[0] == c
    exr = git_bytes(bare, "main:baked/harbour/noon/irradiance.exr")
    assert exr[:4] == b"\x76\x2f\x31\x01"
    # the same again: nothing new
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)
    assert r.returncode == 0, r.stderr
    assert farm_commits(bare) == [c]
