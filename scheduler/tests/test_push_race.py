"""A person's commit is never lost: humans push in a tight loop while the farm checks in.

Real git everywhere: a bare remote with ``core.logAllRefUpdates=always`` (so its reflog records
every move of the branch), humans pushing with the git CLI from their own clones (rebasing and
pushing again when refused), and the farm's :class:`bakefarm.vcs.repo.AssetRepo` fetching,
committing on the fetched head and moving the branch -- the same calls a check-in makes
(:meth:`bakefarm.vcs.checkin.Checkin.run`).  Remote kinds: ``file://`` and smart HTTP
(``git http-backend`` behind a small server with Basic auth, the farm's credentials in its
URL), and local mode (the farm updates the bare repository in place while humans push to it).

After every round: every commit that ``git push`` reported as pushed is an ancestor of the
final branch, and each entry of the remote's reflog moves the branch forward (old is an
ancestor of new, and each entry starts where the one before ended).
"""

from __future__ import annotations

import os
import random
import threading
from pathlib import Path

import pygit2
import pytest
import vcskit
from gitserver import GitHttpServer
from vcskit import FARM_EMAIL, FARM_NAME, git

from bakefarm.vcs.config import VcsConfig
from bakefarm.vcs.repo import AssetRepo, PushRejected, RepoError

ROUNDS = int(os.environ.get("BAKEFARM_PUSH_RACE_ROUNDS", "20"))
HUMANS = 2
PUSHES_PER_HUMAN = 2  # per round, in a tight loop
CHECKINS = 2  # farm check-ins per round, made while the humans push
BAKED_BYTES = 1 << 20  # a check-in carries a baked file of this size (incompressible, like an EXR)
MAX_TRIES = 500  # a push loop that cannot land in this many tries is a hang, not a race
USERS = {"ada": "ada-pw", "farm": "farm s3cret/pw"}  # a password that needs URL quoting


def _human(clone: Path, name: str, rnd: int, pushed: list[str], refusals: list[int], errors: list[str]):
    """Commit and push PUSHES_PER_HUMAN times; on a refusal rebase on the remote and push again."""
    try:
        for n in range(PUSHES_PER_HUMAN):
            (clone / "humans" / name).mkdir(parents=True, exist_ok=True)
            (clone / "humans" / name / f"{rnd}-{n}.txt").write_text(f"{name} {rnd} {n}\n")
            git(clone, "add", "-A")
            git(clone, "commit", "-q", "-m", f"{name} round {rnd} edit {n}")
            for _ in range(MAX_TRIES):
                out = git(clone, "push", "--porcelain", "origin", "HEAD:refs/heads/main", check=False)
                line = [ln for ln in out.splitlines() if ":refs/heads/main\t" in ln]
                if line and line[0][0] in " *":  # git push said: pushed
                    pushed.append(git(clone, "rev-parse", "HEAD"))
                    break
                refusals.append(1)
                git(clone, "fetch", "-q", "origin", "main")
                git(clone, "rebase", "-q", "FETCH_HEAD")
            else:
                errors.append(f"{name}: could not push in {MAX_TRIES} tries")
                return
    except Exception as e:  # reported by the test, not lost in the thread
        errors.append(f"{name}: {type(e).__name__}: {e}")


def _farm(repo: AssetRepo, rnd: int, landed: list[str], stats: dict, errors: list[str]):
    """Check in CHECKINS times: fetch, commit on the head, move the branch; again when refused."""
    try:
        for n in range(CHECKINS):
            baked = random.Random(f"{rnd}/{n}").randbytes(BAKED_BYTES)
            for _ in range(MAX_TRIES):
                head = repo.fetch()
                commit = repo.make_commit(head, {f"baked/{rnd}/{n}.bin": baked},
                                          f"bakefarm: bake {rnd}/{n}\n\nBakefarm-Source-Commit: {head}\n")
                try:
                    repo.update_branch(commit, head)
                except PushRejected:
                    stats["rejections"] += 1
                    continue
                landed.append(commit)
                break
            else:
                errors.append(f"farm: could not check in within {MAX_TRIES} tries")
                return
    except Exception as e:
        errors.append(f"farm: {type(e).__name__}: {e}")


def _reflog(remote: Path) -> list[tuple[str, str]]:
    lines = (remote / "logs" / "refs" / "heads" / "main").read_text().splitlines()
    return [tuple(ln.split()[:2]) for ln in lines]


class Setup:
    def __init__(self, tmp: Path, kind: str):
        self.kind = kind
        root = tmp / "srv"
        root.mkdir()
        self.remote = root / "assets.git"
        git(tmp, "init", "-q", "--bare", "-b", "main", str(self.remote))
        git(self.remote, "config", "core.logAllRefUpdates", "always")
        git(self.remote, "config", "http.receivepack", "true")
        self.http = None
        if kind == "http":
            self.http = GitHttpServer(root, USERS).start()
            human_url, farm_url = self.http.url("assets.git", "ada"), self.http.url("assets.git", "farm")
        elif kind == "file":
            human_url = farm_url = "file://" + str(self.remote)
        else:  # local mode: the farm works in the bare repository itself
            human_url, farm_url = str(self.remote), str(self.remote)
        seed = tmp / "seed"
        git(tmp, "clone", "-q", human_url, str(seed))
        (seed / "README.md").write_text("assets\n")
        vcskit.commit_all(seed, "start")
        self.clones = []
        for i in range(HUMANS):
            clone = tmp / f"human{i}"
            git(tmp, "clone", "-q", human_url, str(clone))
            self.clones.append(clone)
        self.config = VcsConfig.for_data_dir(tmp / "farm", farm_url, author_name=FARM_NAME, author_email=FARM_EMAIL)
        assert self.config.is_url == (kind != "local")
        self.repo = AssetRepo(self.config)

    def close(self):
        if self.http is not None:
            self.http.close()


@pytest.fixture(params=["file", "http", "local"])
def setup(request, tmp_path):
    s = Setup(tmp_path, request.param)
    yield s
    s.close()


def test_humans_pushing_during_check_ins_lose_nothing(setup, capsys, caplog):
    remote = pygit2.Repository(str(setup.remote))
    rounds = ROUNDS if setup.kind != "local" else max(1, ROUNDS // 4)  # the acceptance is per remote kind
    lost_total = non_ff_total = pushed_total = landed_total = 0
    stats = {"rejections": 0}
    human_refusals: list[int] = []
    for rnd in range(rounds):
        for clone in setup.clones:
            vcskit.pull(clone)
        start = len(_reflog(setup.remote))
        pushed: list[str] = []
        landed: list[str] = []
        errors: list[str] = []
        humans = [threading.Thread(target=_human, args=(c, f"h{i}", rnd, pushed, human_refusals, errors))
                  for i, c in enumerate(setup.clones)]
        farm = threading.Thread(target=_farm, args=(setup.repo, rnd, landed, stats, errors))
        for t in humans + [farm]:
            t.start()
        for t in humans + [farm]:
            t.join()
        assert not errors, errors
        final = git(setup.remote, "rev-parse", "main")
        reachable = set(git(setup.remote, "rev-list", final).split())
        lost = [c for c in pushed if c not in reachable]
        lost_farm = [c for c in landed if c not in reachable]
        moves = _reflog(setup.remote)[start:]
        non_ff = [(old, new) for old, new in moves
                  if not (old == new or remote.descendant_of(new, old))]
        breaks = [i for i in range(1, len(moves)) if moves[i][0] != moves[i - 1][1]]
        lost_total += len(lost)
        non_ff_total += len(non_ff) + len(breaks)
        pushed_total += len(pushed)
        landed_total += len(landed)
        assert len(pushed) == HUMANS * PUSHES_PER_HUMAN and len(landed) == CHECKINS
        assert not lost_farm, f"round {rnd}: a check-in the farm was told had landed is gone: {lost_farm}"
        assert len(moves) >= len(pushed) + len(landed) - 1
    with capsys.disabled():
        print(f"\n[push race {setup.kind}] rounds={rounds} human commits pushed={pushed_total} "
              f"farm check-ins={landed_total} farm push rejections={stats['rejections']} "
              f"human push refusals={len(human_refusals)} lost human commits={lost_total} "
              f"non-fast-forward reflog moves={non_ff_total}")
    assert lost_total == 0, f"{lost_total} human commits that git push reported as pushed are gone"
    assert non_ff_total == 0, f"{non_ff_total} moves of the branch were not fast-forwards"
    # the rounds raced: somebody's push was refused because somebody else's landed first
    assert stats["rejections"] + len(human_refusals) > 0
    # the farm's credentials are in no log line (they are in its URL)
    assert not [r for r in caplog.records if "s3cret" in r.getMessage()]


def test_local_compare_and_swap_refuses_a_stale_expected_value(tmp_path):
    """Local mode: the update names the value it expects, and git checks it under the ref lock."""
    s = Setup(tmp_path, "local")
    head = s.repo.fetch()
    mine = s.repo.make_commit(head, {"a.txt": b"farm"}, "bakefarm: a")
    vcskit.pull(s.clones[0])
    (s.clones[0] / "b.txt").write_text("human")
    human = vcskit.commit_all(s.clones[0], "human b")
    with pytest.raises(PushRejected, match="but expected"):
        s.repo.update_branch(mine, head)
    assert git(s.remote, "rev-parse", "main") == human
    again = s.repo.make_commit(s.repo.fetch(), {"a.txt": b"farm"}, "bakefarm: a")
    s.repo.update_branch(again, human)
    assert git(s.remote, "rev-parse", "main") == again
    assert git(s.remote, "rev-parse", "main^") == human


def test_push_over_http_uses_url_credentials_and_never_shows_them(tmp_path, caplog):
    s = Setup(tmp_path, "http")
    try:
        head = s.repo.fetch()
        c = s.repo.make_commit(head, {"x.txt": b"1"}, "bakefarm: x")
        s.repo.update_branch(c, head)
        assert git(s.remote, "rev-parse", "main") == c
        assert s.http.refused > 0, "the server asked for credentials and the farm gave them"
        # a wrong password: the error names the URL without the secret
        bad = AssetRepo(s.config.with_(repo=s.http.url("assets.git", "farm").replace("s3cret", "wr0ng"),
                                       mirror_dir=tmp_path / "m2.git"))
        with pytest.raises(RepoError) as ei:
            bad.fetch()
        assert "wr0ng" not in str(ei.value) and "farm:***@127.0.0.1" in str(ei.value)
        other = bad.repo.create_commit(None, pygit2.Signature("a", "a@b"), pygit2.Signature("a", "a@b"), "m",
                                       bad.repo.TreeBuilder().write(), [])
        with pytest.raises(RepoError) as ei:
            bad._push(str(other), c)
        assert "wr0ng" not in str(ei.value), ei.value
        assert not [r for r in caplog.records if "s3cret" in r.getMessage() or "wr0ng" in r.getMessage()]
    finally:
        s.close()
