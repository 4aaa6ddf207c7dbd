"""Commit-triggered rebakes through the real farm: a bare "remote" and a working clone in temp
dirs, a real uvicorn scheduler with the watcher inside (SQLite and PostgreSQL), two real C++ workers
(``bakefarm-worker run``).  Every change is pushed with the git CLI and announced with a signed
GitHub webhook (the poll interval is an hour, so only webhooks make the farm look).

The tests of this module share one farm and one repository and run in order; each looks only
at the commits it made.  Tiny zones: 32 texels, 3 levels, 4 samples.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scheduler" / "tests"))

import vcskit  # noqa: E402
from farmkit import SUBMIT_TOKEN, WORKER_TOKEN, ThreadServer, make_settings, submitter, wait_until  # noqa: E402
from vcskit import commit_all, git, pull  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SECRETS = {"github_secret": "gh-secret-123", "gitea_secret": "gitea-secret-456", "gitlab_token": "gl-token-789"}


def _worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


def _has_daemon() -> bool:
    exe = _worker_exe()
    return exe.exists() and subprocess.run([str(exe), "run", "--help"], capture_output=True).returncode == 0




class VcsServer(ThreadServer):
    """The app with a watcher, under uvicorn in a thread."""

    @property
    def watcher(self):
        return self.app.state.vcs


class Farm:
    def __init__(self, tmp: Path, db_url: str):
        self.tmp = tmp
        self.remote, self.work = vcskit.make_remote(tmp)
        self.url_repo = "file://" + str(self.remote)
        from bakefarm.vcs.config import VcsConfig

        self.vcs = VcsConfig.for_data_dir(tmp / "farm", self.url_repo, author_name=vcskit.FARM_NAME,
                                          author_email=vcskit.FARM_EMAIL, samples=4, poll_interval_s=3600,
                                          push_backoff_s=0.05, **SECRETS)
        self.settings = make_settings(tmp, db_url, heartbeat_interval_s=0.5,
                                      lease_seconds=30.0, log_level="INFO")
        self.server = VcsServer(self.settings, self.vcs)
        self.workers = [self._worker(i) for i in range(2)]
        self.logs = _Capture()
        logging.getLogger("bakefarm").addHandler(self.logs)

    def _worker(self, i: int) -> subprocess.Popen:
        cache = self.tmp / f"cache{i}"
        cache.mkdir(exist_ok=True)
        return subprocess.Popen([str(_worker_exe()), "run", "--server", self.server.url, "--token", WORKER_TOKEN,
                                 "--name", f"w{i}", "--cache", str(cache), "--threads", "1", "--wait", "1",
                                 "--backoff-max", "1"], stdout=open(self.tmp / f"w{i}.log", "ab"),
                                stderr=subprocess.STDOUT)

    # ---------------------------------------------------------------- webhooks
    def payload(self, repo_url=None, ref="refs/heads/main", after=None) -> bytes:
        return json.dumps({"ref": ref, "after": after or git(self.work, "rev-parse", "HEAD"),
                           "repository": {"full_name": "studio/assets",
                                          "clone_url": repo_url or self.url_repo}}).encode()

    def github(self, body: bytes, signature: str | None = "valid") -> httpx.Response:
        from bakefarm.vcs.webhooks import sign_github

        h = {"X-GitHub-Event": "push", "Content-Type": "application/json"}
        if signature == "valid":
            h["X-Hub-Signature-256"] = sign_github(SECRETS["github_secret"], body)
        elif signature is not None:
            h["X-Hub-Signature-256"] = signature
        return httpx.post(self.server.url + "/api/v1/vcs/webhook", content=body, headers=h)

    def status(self) -> dict:
        return httpx.get(self.server.url + "/api/v1/vcs/status").json()

    def push_and_wait(self, timeout: float = 600.0) -> dict:
        """Announce the remote's head with a signed webhook and wait until the farm is idle again."""
        before = self.status()["fetches"]
        r = self.github(self.payload())
        assert r.status_code == 200 and r.json()["triggered"], r.text
        return self.wait_idle(before, timeout)

    def wait_idle(self, fetches_before: int, timeout: float = 600.0) -> dict:
        def idle():
            s = self.status()
            return s if s["fetches"] > fetches_before and not s["products"] and not s["groups"] else None

        return wait_until(idle, timeout, "the watcher to finish")

    def head(self) -> str:
        return git(self.remote, "rev-parse", "main")

    def new_commits(self, since: str) -> list[str]:
        return git(self.remote, "rev-list", "--first-parent", "--reverse", f"{since}..main").splitlines()

    def farm_commits(self, since: str) -> list[str]:
        return [c for c in self.new_commits(since)
                if git(self.remote, "log", "-1", "--format=%ae", c) == vcskit.FARM_EMAIL]

    def bakes(self) -> list[dict]:
        return httpx.get(self.server.url + "/api/v1/bakes", params={"limit": 1000}).json()

    def commit_bakes_since(self, n_before: int) -> list[dict]:
        """Bakes created after the first ``n_before`` (oldest first)."""
        return list(reversed(self.bakes()))[n_before:]

    def freeze(self):
        for p in self.workers:
            p.send_signal(signal.SIGSTOP)

    def thaw(self):
        for p in self.workers:
            p.send_signal(signal.SIGCONT)

    def close(self):
        logging.getLogger("bakefarm").removeHandler(self.logs)
        self.thaw()
        for p in self.workers:
            p.send_signal(signal.SIGTERM)
        for p in self.workers:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        self.server.stop()


class _Capture(logging.Handler):
    def __init__(self):
        super().__init__(logging.DEBUG)
        self.records: list[str] = []

    def emit(self, record):
        self.records.append(record.getMessage())

    def grep(self, text: str) -> list[str]:
        return [r for r in self.records if text in r]


def trailers(repo: Path, commit: str) -> list[tuple[str, str]]:
    from bakefarm.vcs.repo import parse_trailers

    return parse_trailers(vcskit.message(repo, commit))


def inputs_trailers(repo: Path, commit: str) -> dict[str, str]:
    """{product key: inputs hash} of a check-in."""
    out = {}
    for k, v in trailers(repo, commit):
        if k == "Bakefarm-Inputs-Hash":
            h, key = v.split()
            out[key] = h
    return out


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def vf(request, tmp_path_factory):
    if not _has_daemon():  # a missing or broken worker build is a failure, not a skip
        pytest.fail(f"{_worker_exe()} is missing or has no 'run' command (run make build)")
    tmp = tmp_path_factory.mktemp("vcsfarm")
    db_url = f"sqlite:///{tmp / 'farm.db'}" if request.param == "sqlite" else \
        request.getfixturevalue("postgres").new_database()
    f = Farm(tmp, db_url)
    try:
        f.wait_idle(0, 900)  # the first fetch plans the whole tree (the deadline only bounds a hang)
        yield f
    finally:
        f.close()


ALL_HARBOUR = {"harbour/dusk/irradiance", "harbour/noon/irradiance", "harbour/ao", "harbour/height"}


def test_first_start_bakes_every_product_and_checks_them_in(vf):
    (c,) = vf.farm_commits(git(vf.remote, "rev-list", "--max-parents=0", "main"))
    keys = set(inputs_trailers(vf.remote, c))
    assert keys == ALL_HARBOUR | {k.replace("harbour", "oldtown") for k in ALL_HARBOUR}
    files = vcskit.changed_files(vf.remote, c)
    assert "baked/harbour/noon/irradiance.exr" in files and "baked/oldtown/ao.exr" in files
    assert all(f.startswith("baked/") for f in files)


def test_lighting_only_commit_bakes_only_that_time_of_day(vf):
    pull(vf.work)
    start = vf.head()
    n = len(vf.bakes())
    vcskit.set_sun(vf.work, "harbour", "noon", 101.0)
    src = commit_all(vf.work, "harbour: morning-ish sun at noon")
    vf.push_and_wait()
    bakes = vf.commit_bakes_since(n)
    assert ([(b["zone"], b["tod"], b["product"], b["source_ref"]) for b in bakes]
            == [("harbour", "noon", "irradiance", src)])
    (c,) = vf.farm_commits(start)
    assert vcskit.changed_files(vf.remote, c) == ["baked/harbour/noon/irradiance.exr",
                                                  "baked/harbour/noon/irradiance_contact.png",
                                                  "baked/harbour/noon/irradiance_section.png",
                                                  "baked/harbour/noon/manifest.json"]
    # the check-in's trailers: the source commit, and the inputs hash of the product
    t = trailers(vf.remote, c)
    assert ("Bakefarm-Source-Commit", src) in t
    (key, h), = inputs_trailers(vf.remote, c).items()
    assert key == "harbour/noon/irradiance"
    manifest = json.loads(git(vf.remote, "show", f"{c}:baked/harbour/noon/manifest.json"))
    entry = manifest["products"]["irradiance"]
    assert entry["inputs_hash"] == h and entry["source_commit"] == src
    assert entry["inputs"]["settings"]["samples"] == 4
    # the farm's own commit did not trigger anything
    assert vf.commit_bakes_since(n + 1) == []
    assert vcskit.git(vf.remote, "log", "-1", "--format=%an <%ae>", c) == f"{vcskit.FARM_NAME} <{vcskit.FARM_EMAIL}>"


def test_geometry_commit_bakes_every_time_of_day_and_ao_and_height(vf):
    pull(vf.work)
    start = vf.head()
    n = len(vf.bakes())
    vcskit.move_ground(vf.work, "oldtown", 0.25)
    src = commit_all(vf.work, "oldtown: raise the ground")
    vf.push_and_wait()
    got = {(b["tod"], b["product"]) for b in vf.commit_bakes_since(n)}
    assert got == {("dusk", "irradiance"), ("noon", "irradiance"), (None, "ao"), (None, "height")}
    (c,) = vf.farm_commits(start)  # one check-in for the products of one source commit
    assert set(inputs_trailers(vf.remote, c)) == {"oldtown/dusk/irradiance", "oldtown/noon/irradiance",
                                                  "oldtown/ao", "oldtown/height"}
    files = vcskit.changed_files(vf.remote, c)
    assert {"baked/oldtown/ao.exr", "baked/oldtown/height.exr", "baked/oldtown/manifest.json",
            "baked/oldtown/dusk/irradiance.exr", "baked/oldtown/noon/irradiance.exr"} <= set(files)
    assert not [f for f in files if not f.startswith("baked/oldtown/")]
    assert ("Bakefarm-Source-Commit", src) in trailers(vf.remote, c)


def test_cli_submit_of_what_the_watcher_baked_is_a_cache_hit(vf):
    """One inputs key (bakefarm.farm.inputs): ``bakefarm submit`` of the zone the watcher has just
    baked for a commit, with the watcher's quality and samples, finds the watcher's bakes
    (deduplicated, the same bake ids) and queues nothing."""
    from bakefarm.farm_cli import submit

    pull(vf.work)
    baked = {(b["tod"], b["product"]): b["bake_id"] for b in reversed(vf.bakes())  # newest wins
             if b["zone"] == "oldtown" and b["source"] == "commit" and b["state"] == "done"}
    n = len(vf.bakes())
    with submitter(vf.server.url) as client:
        got = submit(client, vf.work / "zones" / "oldtown", "noon", ("irradiance", "ao", "height"),
                     quality=vf.vcs.quality, samples=vf.vcs.samples, ref="artist: same inputs")
    assert [(b["tod"], b["product"], b["deduplicated"]) for b in got] == [
        ("noon", "irradiance", True), (None, "ao", True), (None, "height", True)]
    assert {(b["tod"], b["product"]): b["bake_id"] for b in got} == {
        k: baked[k] for k in (("noon", "irradiance"), (None, "ao"), (None, "height"))}
    assert len(vf.bakes()) == n  # nothing was queued


def test_commit_touching_nothing_relevant_bakes_nothing(vf):
    pull(vf.work)
    start = vf.head()
    n = len(vf.bakes())
    (vf.work / "README.md").write_text("asset repo, now with notes\n")
    # a comment in zone.toml and an explicit default (tile_size only cuts jobs differently)
    zt = vf.work / "zones" / "harbour" / "zone.toml"
    zt.write_text("# harbour: the tiny test zone\n" + zt.read_text().replace("tile_size = 16", "tile_size = 8"))
    commit_all(vf.work, "notes, a comment and smaller tiles")
    vf.push_and_wait()
    assert vf.commit_bakes_since(n) == []
    assert vf.farm_commits(start) == []


def test_revert_to_earlier_content_bakes_nothing_and_restores_the_files(vf):
    pull(vf.work)
    start = vf.head()
    before = git(vf.remote, "rev-parse", "main:baked/harbour/noon/irradiance.exr")
    n = len(vf.bakes())
    vcskit.set_sun(vf.work, "harbour", "noon", 77.0)
    commit_all(vf.work, "try a sun")
    vf.push_and_wait()
    assert len(vf.commit_bakes_since(n)) == 1
    pull(vf.work)
    vcskit.set_sun(vf.work, "harbour", "noon", 101.0)  # back to what is in the cache
    commit_all(vf.work, "back to the earlier sun")
    vf.push_and_wait()
    assert len(vf.commit_bakes_since(n)) == 1, "the revert was not baked again"
    commits = vf.farm_commits(start)
    assert len(commits) == 2
    assert git(vf.remote, "rev-parse", "main:baked/harbour/noon/irradiance.exr") == before
    assert "cached result" in vcskit.message(vf.remote, commits[-1])


def test_rerunning_the_watcher_makes_no_second_commit(vf):
    start = vf.head()
    n = len(vf.bakes())
    # the same watcher, asked again
    vf.push_and_wait()
    # a fresh watcher with no state (plans from the tree: everything matches its manifest)
    from bakefarm.vcs.backend import FarmBackend
    from bakefarm.vcs.watcher import Watcher

    st = vf.server.app.state.farm
    fresh = Watcher(vf.vcs.with_(state_path=vf.tmp / "fresh-state.json"),
                    FarmBackend(st.farm, st.store, vf.settings.zones_path))
    fresh.run_until_idle(60)
    assert fresh.snapshot()["checkins"] == []
    assert vf.head() == start and vf.commit_bakes_since(n) == []


def test_human_commit_while_baking_is_preserved_and_the_farm_commits_on_top(vf):
    pull(vf.work)
    start = vf.head()
    vf.freeze()
    try:
        vcskit.set_sun(vf.work, "oldtown", "noon", 200.0)
        src = commit_all(vf.work, "oldtown: evening-ish sun")
        before = vf.status()["fetches"]
        assert vf.github(vf.payload()).json()["triggered"]
        wait_until(lambda: vf.status()["products"], 30, "the bake to be queued")
        # meanwhile an artist pushes something unrelated
        (vf.work / "NOTES.md").write_text("remember the harbour lights\n")
        human = commit_all(vf.work, "notes")
    finally:
        vf.thaw()
    vf.wait_idle(before)
    (c,) = vf.farm_commits(start)
    assert git(vf.remote, "rev-parse", f"{c}^") == human, "the check-in sits on the human commit"
    assert human in git(vf.remote, "rev-list", "main").split()
    assert ("Bakefarm-Source-Commit", src) in trailers(vf.remote, c)
    assert git(vf.remote, "show", "main:NOTES.md") == "remember the harbour lights"


def test_result_made_stale_by_a_newer_commit_is_never_checked_in(vf):
    pull(vf.work)
    start = vf.head()
    n = len(vf.bakes())
    vf.freeze()
    try:
        p = vf.work / "zones" / "harbour" / "lighting" / "dusk.toml"
        p.write_text("[sun]\nazimuth = 10.0\nelevation = 5.0\nirradiance = 300.0\n\n" + p.read_text())
        first = commit_all(vf.work, "dusk: a low sun")
        before = vf.status()["fetches"]
        assert vf.github(vf.payload()).json()["triggered"]
        wait_until(lambda: vf.status()["products"], 30, "the first bake to be queued")
        p.write_text(p.read_text().replace("irradiance = 300.0", "irradiance = 150.0"))
        second = commit_all(vf.work, "dusk: dimmer")
        assert vf.github(vf.payload()).json()["triggered"]
        wait_until(lambda: any(b["source_ref"] == second for b in vf.commit_bakes_since(n)), 30, "the second bake")
    finally:
        vf.thaw()
    vf.wait_idle(before)
    bakes = vf.commit_bakes_since(n)
    old = [b for b in bakes if b["source_ref"] == first]
    new = [b for b in bakes if b["source_ref"] == second]
    assert len(old) == 1 and len(new) == 1
    wait_until(lambda: httpx.get(f"{vf.server.url}/api/v1/bakes/{old[0]['bake_id']}").json()["state"]
               in ("cancelled", "done"), 30, "the superseded bake to end")
    old_detail = httpx.get(f"{vf.server.url}/api/v1/bakes/{old[0]['bake_id']}").json()
    assert "superseded" in old_detail["message"]
    commits = vf.farm_commits(start)
    assert len(commits) == 1
    assert ("Bakefarm-Source-Commit", second) in trailers(vf.remote, commits[0])
    sources = [v for c in commits for k, v in trailers(vf.remote, c) if k == "Bakefarm-Source-Commit"]
    assert first not in sources
    assert vf.logs.grep("superseded by")


def test_rejected_push_is_retried_on_the_new_head(vf):
    pull(vf.work)
    start = vf.head()
    other = vf.tmp / "other"
    if not other.exists():
        git(vf.tmp, "clone", "-q", str(vf.remote), str(other))
    pushed = []

    def concurrent_push(attempt, commit):
        if attempt == 1:  # another clone wins the race just before the farm pushes
            vcskit.pull(other)
            (other / "RACE.md").write_text("I pushed first\n")
            pushed.append(commit_all(other, "a push that races the farm"))

    vf.server.watcher.checkin.before_push = concurrent_push
    try:
        vcskit.set_sun(vf.work, "oldtown", "noon", 210.0)
        commit_all(vf.work, "oldtown: sun again")
        vf.push_and_wait()
    finally:
        vf.server.watcher.checkin.before_push = None
    (c,) = vf.farm_commits(start)
    assert git(vf.remote, "rev-parse", f"{c}^") == pushed[0]
    rec = vf.status()["checkins"][-1]
    assert rec["rejections"] == 1 and rec["attempts"] == 2
    assert vf.logs.grep("rejected")


def test_bad_input_fails_that_product_only_and_the_fix_bakes(vf):
    pull(vf.work)
    start = vf.head()
    n = len(vf.bakes())
    glb = vf.work / "zones" / "oldtown" / "geometry" / "ground.glb"
    good = glb.read_bytes()
    glb.write_bytes(good[:40])  # truncated: every oldtown product fails
    lit = vf.work / "zones" / "harbour" / "lighting" / "noon.toml"
    lit.write_text(lit.read_text().replace('type = "gradient"', 'type = "gradiant"'))  # harbour noon fails
    vcskit.move_ground(vf.work, "harbour", 0.125)  # ... while harbour's geometry change bakes the rest
    src = commit_all(vf.work, "broken oldtown geometry, a typo in harbour noon, harbour ground moved")
    vf.push_and_wait()
    failed = [b for b in vf.commit_bakes_since(n) if b["state"] == "failed"]
    assert {(b["zone"], b["tod"], b["product"]) for b in failed} == {
        ("oldtown", "dusk", "irradiance"), ("oldtown", "noon", "irradiance"), ("oldtown", None, "ao"),
        ("oldtown", None, "height"), ("harbour", "noon", "irradiance")}
    msg = next(b["message"] for b in failed if b["zone"] == "oldtown")
    assert "zones/oldtown/geometry/ground.glb" in msg
    msg = next(b["message"] for b in failed if b["zone"] == "harbour")
    assert "zones/harbour/lighting/noon.toml: field 'sky.type'" in msg
    assert vf.logs.grep("zones/harbour/lighting/noon.toml: field 'sky.type'")
    assert any("ground.glb" in f["message"] for f in vf.status()["failures"])
    r = subprocess.run([sys.executable, "-m", "bakefarm.cli", "status", "--once", "--server", vf.server.url],
                       capture_output=True, text=True, timeout=60, env={**os.environ, "COLUMNS": "200"})
    assert r.returncode == 0 and "ground.glb" in r.stdout and "field 'sky.type'" in r.stdout, r.stdout
    (c,) = vf.farm_commits(start)
    assert set(inputs_trailers(vf.remote, c)) == {"harbour/dusk/irradiance", "harbour/ao", "harbour/height"}
    assert ("Bakefarm-Source-Commit", src) in trailers(vf.remote, c)
    # the fix bakes normally
    pull(vf.work)
    fix_start = vf.head()
    glb.write_bytes(good)
    lit.write_text(lit.read_text().replace('type = "gradiant"', 'type = "gradient"'))
    fix = commit_all(vf.work, "fix oldtown geometry and the noon typo")
    vf.push_and_wait()
    (c,) = vf.farm_commits(fix_start)
    keys = set(inputs_trailers(vf.remote, c))
    # oldtown is back to its checked-in content: nothing to bake there; harbour noon bakes anew
    assert keys == {"harbour/noon/irradiance"}
    assert ("Bakefarm-Source-Commit", fix) in trailers(vf.remote, c)


def test_deleted_time_of_day_and_zone_are_removed_in_the_next_checkin(vf):
    pull(vf.work)
    start = vf.head()
    git(vf.work, "rm", "-q", "zones/harbour/lighting/dusk.toml")
    git(vf.work, "rm", "-q", "-r", "zones/oldtown")
    src = commit_all(vf.work, "drop harbour dusk and the old town")
    vf.push_and_wait()
    (c,) = vf.farm_commits(start)
    t = trailers(vf.remote, c)
    assert ("Bakefarm-Source-Commit", src) in t
    assert {v for k, v in t if k == "Bakefarm-Removed"} == {"baked/harbour/dusk", "baked/oldtown"}
    tree = git(vf.remote, "ls-tree", "-r", "--name-only", "main").splitlines()
    assert not [p for p in tree if p.startswith(("baked/oldtown/", "baked/harbour/dusk/"))]
    assert "baked/harbour/noon/irradiance.exr" in tree


# ------------------------------------------------------------------------------------ webhooks


def test_webhooks_of_the_three_providers_trigger_a_fetch(vf):
    from bakefarm.vcs.webhooks import sign_gitea

    body = vf.payload()
    for send in (
        lambda: vf.github(body),
        lambda: httpx.post(vf.server.url + "/api/v1/vcs/webhook", content=body,
                           headers={"X-Gitea-Event": "push", "X-GitHub-Event": "push",
                                    "X-Gitea-Signature": sign_gitea(SECRETS["gitea_secret"], body)}),
        lambda: httpx.post(vf.server.url + "/api/v1/vcs/webhook",
                           content=json.dumps({"object_kind": "push", "ref": "refs/heads/main",
                                               "after": vf.head(),
                                               "project": {"path_with_namespace": "studio/assets",
                                                           "git_http_url": vf.url_repo}}).encode(),
                           headers={"X-Gitlab-Event": "Push Hook", "X-Gitlab-Token": SECRETS["gitlab_token"]}),
    ):
        before = vf.status()["fetches"]
        r = send()
        assert r.status_code == 200 and r.json()["triggered"], r.text
        wait_until(lambda before=before: vf.status()["fetches"] > before, 120, "a fetch")


def test_wrong_or_missing_signatures_get_401_and_trigger_nothing(vf):
    from bakefarm.vcs.webhooks import sign_gitea, sign_github

    body = vf.payload()
    url = vf.server.url + "/api/v1/vcs/webhook"
    before = vf.status()["fetches"]
    cases = [
        {"X-GitHub-Event": "push"},
        {"X-GitHub-Event": "push", "X-Hub-Signature-256": sign_github("not-the-secret", body)},
        {"X-GitHub-Event": "push", "X-Hub-Signature-256": sign_github(SECRETS["github_secret"], body + b" ")},
        {"X-Gitea-Event": "push"},
        {"X-Gitea-Event": "push", "X-Gitea-Signature": sign_gitea("nope", body)},
        {"X-Gitlab-Event": "Push Hook"},
        {"X-Gitlab-Event": "Push Hook", "X-Gitlab-Token": "gl-token-78"},
        {},
        {"Authorization": f"Bearer {SUBMIT_TOKEN}"},  # a bearer token is not a webhook signature
    ]
    triggers = len(vf.logs.grep("fetch triggered"))
    for h in cases:
        r = httpx.post(url, content=body, headers=h)
        assert r.status_code == 401, (h, r.text)
    # a webhook triggers (or not) before it is answered: none of these did
    assert len(vf.logs.grep("fetch triggered")) == triggers
    _fetches_only_for_a_valid_hook(vf, before)
    assert vf.logs.grep("webhook refused")


def _fetches_only_for_a_valid_hook(vf, before: int) -> None:
    """One valid webhook now: once its fetch is done, exactly one fetch happened since ``before``."""
    r = vf.github(vf.payload())
    assert r.status_code == 200 and r.json()["triggered"], r.text
    wait_until(lambda: vf.status()["fetches"] > before, 60, "the fetch of the valid webhook")
    assert vf.status()["fetches"] == before + 1


def test_payload_for_another_repo_or_branch_is_ignored_with_a_log_line(vf):
    before = vf.status()["fetches"]
    triggers = len(vf.logs.grep("fetch triggered"))
    r = vf.github(vf.payload(ref="refs/heads/feature"))
    assert r.status_code == 200 and not r.json()["triggered"]
    assert "feature" in r.json()["ignored"]
    r = vf.github(json.dumps({"ref": "refs/heads/main", "after": "0" * 40,
                              "repository": {"full_name": "someone/else",
                                             "clone_url": "https://git.example.com/someone/else.git"}}).encode())
    assert r.status_code == 200 and not r.json()["triggered"]
    assert len(vf.logs.grep("fetch triggered")) == triggers
    _fetches_only_for_a_valid_hook(vf, before)
    lines = vf.logs.grep("webhook ignored")
    assert any("refs/heads/feature" in line and "watches branch main" in line for line in lines)
    assert any("someone/else" in line for line in lines)
