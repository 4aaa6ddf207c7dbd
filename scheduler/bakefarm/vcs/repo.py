"""The watched asset repository through pygit2 (libgit2): fetch, walk, read trees, update the branch.

Two modes (:class:`bakefarm.vcs.config.VcsConfig`):

* **mirror** -- ``repo`` is a URL (``file://``, ``https://``, ``ssh://``, ``user@host:path``).
  A bare mirror at ``mirror_dir`` fetches the branch into ``refs/remotes/<remote>/<branch>``;
  a check-in is a commit in the mirror pushed to ``refs/heads/<branch>`` of the remote by the
  git CLI with ``--force-with-lease=refs/heads/<branch>:<the head it was made on>``.  The
  remote's ``receive-pack`` applies the update only if the branch is still at that head,
  checked under its lock on the reference: a compare-and-swap that the *remote* enforces, so a
  human push landing at any moment before it is never overwritten.  (libgit2's push is not
  used: its local transport checks fast-forward against the ref it read at connect time and
  then sets the remote ref with force.)  A refused update is :class:`PushRejected`; the
  caller fetches and re-commits.
* **local** -- ``repo`` is a path to a repository (bare, or one whose working copy does not
  have the branch checked out).  It is read in place; a check-in moves ``refs/heads/<branch>``
  with ``git update-ref <ref> <new> <expected>``, which compares under the reference's lock,
  so a concurrent update is a rejection too.

Nothing here ever rewrites history: the branch only ever moves to a descendant of where it was.
URL credentials never reach a command line, a log line or an exception text
(:func:`bakefarm.vcs.config.redact`).
"""

from __future__ import annotations

import hashlib
import logging
import os
import subprocess
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pygit2
from pygit2.enums import FileMode, ObjectType, SortMode

from .config import VcsConfig, redact, split_credentials

__all__ = ["AssetRepo", "RepoError", "PushRejected", "WalkResult", "parse_trailers"]

log = logging.getLogger("bakefarm.vcs")


class RepoError(Exception):
    """The repository cannot be read, fetched or updated."""


class PushRejected(RepoError):
    """The branch moved (non-fast-forward) or the remote refused the update."""


@dataclass
class WalkResult:
    """New first-parent commits (oldest first) and the commit to diff the first one against.

    ``replan`` is set (with ``why``) when the history no longer leads to the last processed
    commit: the caller then plans from the tree of ``head``.
    """

    head: str | None
    commits: list[str]
    base: str | None
    replan: bool = False
    why: str = ""


def parse_trailers(message: str) -> list[tuple[str, str]]:
    """``Key: value`` lines of the last paragraph of a commit message, in order (repeats kept)."""
    paras = [p for p in message.strip().split("\n\n") if p.strip()]
    if len(paras) < 2:
        return []
    out = []
    for line in paras[-1].splitlines():
        key, sep, value = line.partition(":")
        if sep and key and " " not in key.strip() and value.startswith(" "):
            out.append((key.strip(), value.strip()))
        elif line.strip():
            return []  # not a trailer block
    return out


# what the farm pushes is compressed textures and previews: git's delta search over them costs
# more than it saves (11 MB of them pushed at load 24: 7.5-8.4 s with it, 4.3-4.9 s without), and
# so does deflating them again into the pack (2.5 MB: 0.25-0.34 s a push at level 0 against
# 0.31-0.48 s at git's default, load 6); the objects and their ids are the same either way
_NO_DELTAS = ["-c", "pack.window=0", "-c", "pack.compression=0"]

#: blobs from this size on are written into the mirror as loose objects at zlib level 0
STORED_LOOSE_BYTES = 64 << 10

GIT_TIMEOUT_S = 600.0  # a push or ref update that takes longer is a failure, never a hang

# git's credential helper protocol: the credentials come from the environment of the git
# process (readable by its owner only), never from its command line
_CREDENTIAL_HELPER = ('!f() { test "$1" = get && printf "username=%s\\npassword=%s\\n" '
                      '"$BAKEFARM_GIT_USERNAME" "$BAKEFARM_GIT_PASSWORD"; }; f')


class AssetRepo:
    """One watched repository and branch.  Thread-safe: one lock around libgit2 calls."""

    def __init__(self, config: VcsConfig):
        self.config = config
        self.lock = threading.RLock()
        self.repo = self._open()
        self.atomic_push = True  # the remote takes ``git push --atomic`` (cleared when it says it does not)

    # ------------------------------------------------------------------ opening
    def _open(self) -> pygit2.Repository:
        c = self.config
        if c.is_url:
            path = Path(c.mirror_dir)
            if (path / "HEAD").exists():
                repo = pygit2.Repository(str(path))
            else:
                path.parent.mkdir(parents=True, exist_ok=True)
                repo = pygit2.init_repository(str(path), bare=True)
            names = [r.name for r in repo.remotes]
            spec = f"+refs/heads/{c.branch}:refs/remotes/{c.remote_name}/{c.branch}"
            if c.remote_name in names:
                if repo.remotes[c.remote_name].url != c.repo:
                    repo.remotes.set_url(c.remote_name, c.repo)
            else:
                repo.remotes.create(c.remote_name, c.repo, spec)
            return repo
        p = Path(c.repo)
        try:
            repo = pygit2.Repository(str(p))
        except (pygit2.GitError, KeyError) as e:
            raise RepoError(redact(f"vcs repo {c.repo}: not a git repository ({e})")) from None
        if not repo.is_bare and not repo.head_is_unborn and not repo.head_is_detached \
                and repo.head.name == c.branch_ref:
            raise RepoError(f"vcs repo {c.display_repo}: branch {c.branch} is checked out in its working copy; "
                            "the farm cannot commit under it -- point it at a bare repository or use "
                            f"file://{p.absolute()} (mirror mode)")
        return repo

    @property
    def path(self) -> Path:
        return Path(self.repo.path)

    # ------------------------------------------------------------------ reading
    def fetch(self) -> str | None:
        """Bring the branch up to date (mirror mode); returns its head (None: no such branch)."""
        with self.lock:
            if self.config.is_url:
                try:
                    self.repo.remotes[self.config.remote_name].fetch(
                        [f"+refs/heads/{self.config.branch}:{self.config.tracking_ref()}"],
                        prune=pygit2.enums.FetchPrune.NO_PRUNE)
                except pygit2.GitError as e:
                    raise RepoError(redact(f"fetch {self.config.repo} {self.config.branch}: {e}")) from None
            return self.head()

    def head(self) -> str | None:
        with self.lock:
            try:
                ref = self.repo.references.get(self.config.tracking_ref())
            except pygit2.GitError:
                ref = None
            if ref is None:
                return None
            return str(ref.resolve().target)

    def has(self, sha: str | None) -> bool:
        if not sha:
            return False
        with self.lock:
            try:
                obj = self.repo.get(sha)
            except (ValueError, pygit2.GitError):
                return False
            return obj is not None and obj.type == ObjectType.COMMIT

    def commit(self, sha: str) -> pygit2.Commit:
        with self.lock:
            c = self.repo.get(sha)
            if c is None or c.type != ObjectType.COMMIT:
                raise RepoError(f"no commit {sha}")
            return c

    def is_ancestor(self, ancestor: str, descendant: str) -> bool:
        """``ancestor`` == ``descendant`` or reachable from it."""
        if ancestor == descendant:
            return True
        with self.lock:
            return self.repo.descendant_of(descendant, ancestor)

    def first_parent_walk(self, last: str | None, head: str | None, limit: int = 10000) -> WalkResult:
        """The first-parent commits after ``last`` up to ``head``, oldest first.

        The walk goes down ``head``'s first parents until a commit that ``last`` contains
        (``last`` itself, or the fork point when a merge brought ``last`` in as a second
        parent); the first new commit is diffed against ``last`` -- what was processed -- and
        each later one against its first parent.  When ``last`` is unknown, gone (a force-push
        and garbage collection) or not contained in ``head`` (history rewritten), the answer
        is ``replan``: plan from the tree of ``head``.
        """
        if head is None:
            return WalkResult(None, [], last)
        if last is None:
            return WalkResult(head, [], None, replan=True, why="no earlier commit was processed")
        if last == head:
            return WalkResult(head, [], last)
        if not self.has(last):
            return WalkResult(head, [], last, replan=True,
                              why=f"the last processed commit {last[:12]} is not in the repository any more")
        if not self.is_ancestor(last, head):
            return WalkResult(head, [], last, replan=True,
                              why=f"{self.config.branch} at {head[:12]} no longer contains the last processed "
                                  f"commit {last[:12]} (force-push?)")
        chain: list[str] = []
        with self.lock:
            walker = self.repo.walk(head, SortMode.NONE)
            walker.simplify_first_parent()
            for c in walker:
                sha = str(c.id)
                if sha == last or self.repo.descendant_of(last, sha):
                    break
                chain.append(sha)
                if len(chain) > limit:
                    return WalkResult(head, [], last, replan=True,
                                      why=f"more than {limit} new commits: planning from the tree")
            else:
                return WalkResult(head, [], last, replan=True,
                                  why=f"the first-parent history of {head[:12]} does not meet {last[:12]}")
        chain.reverse()
        return WalkResult(head, chain, last)

    def first_parent(self, sha: str) -> str | None:
        c = self.commit(sha)
        return str(c.parent_ids[0]) if c.parent_ids else None

    def tree_of(self, sha: str | None) -> pygit2.Tree | None:
        if sha is None:
            return None
        with self.lock:
            return self.commit(sha).tree

    def entry(self, tree: pygit2.Tree | None, path: str):
        """The object at ``path`` in ``tree`` (blob or tree), or None."""
        if tree is None:
            return None
        with self.lock:
            try:
                return self.repo.get(tree[path].id)
            except KeyError:
                return None

    def entry_id(self, tree: pygit2.Tree | None, path: str) -> str | None:
        if tree is None:
            return None
        with self.lock:
            try:
                return str(tree[path].id)
            except KeyError:
                return None

    def read(self, tree: pygit2.Tree | None, path: str) -> bytes | None:
        obj = self.entry(tree, path)
        if obj is None or obj.type != ObjectType.BLOB:
            return None
        return obj.data

    def list_dir(self, tree: pygit2.Tree | None, path: str) -> list[tuple[str, str, str]]:
        """(name, kind "tree"|"blob", oid) of the entries of folder ``path`` (sorted)."""
        sub = tree if path in ("", ".") else self.entry(tree, path)
        if sub is None or sub.type != ObjectType.TREE:
            return []
        with self.lock:
            return sorted((e.name, "tree" if e.type == ObjectType.TREE else "blob", str(e.id)) for e in sub)

    def walk_files(self, tree: pygit2.Tree | pygit2.Object | None, prefix: str = "") -> Iterator[tuple[str, str, int]]:
        """(path relative to ``tree``, blob oid, filemode) of every file below ``tree``."""
        if tree is None:
            return
        with self.lock:
            stack = [(tree, prefix)]
            out = []
            while stack:
                t, base = stack.pop()
                for e in t:
                    p = f"{base}{e.name}"
                    if e.type == ObjectType.TREE:
                        stack.append((self.repo.get(e.id), p + "/"))
                    elif e.type == ObjectType.BLOB:
                        out.append((p, str(e.id), int(e.filemode)))
        yield from sorted(out)

    def changed_paths(self, old: str | None, new: str) -> list[str]:
        """Paths that differ between the trees of two commits (renames as delete + add)."""
        with self.lock:
            new_tree = self.commit(new).tree
            if old is None:
                return [p for p, _, _ in self.walk_files(new_tree)]
            diff = self.repo.diff(self.commit(old).tree, new_tree)
            paths = set()
            for d in diff.deltas:
                paths.add(d.old_file.path)
                paths.add(d.new_file.path)
            return sorted(paths)

    def blob_bytes(self, oid: str) -> bytes:
        with self.lock:
            return self.repo.get(oid).data

    def describe(self, sha: str) -> str:
        c = self.commit(sha)
        return f"{sha[:12]} {c.message.strip().splitlines()[0] if c.message.strip() else ''}"[:120]

    # ------------------------------------------------------------------ writing
    def make_commit(self, parent: str, changes: dict[str, bytes | None], message: str) -> str:
        """A commit on ``parent`` whose tree is the parent's with ``changes`` applied
        (path -> bytes to write, or None to remove the file or folder).  No working copy."""
        c = self.config
        with self.lock:
            base = self.commit(parent)
            index = pygit2.Index()
            index.read_tree(base.tree)
            for path, data in sorted(changes.items()):
                if data is None:
                    try:
                        index.remove_directory(path)
                    except (OSError, pygit2.GitError, KeyError):
                        pass
                    try:
                        index.remove(path)
                    except (OSError, pygit2.GitError, KeyError):
                        pass
                    continue
                index.add(pygit2.IndexEntry(path, self.blob(data), FileMode.BLOB))
            tree = index.write_tree(self.repo)
            sig = pygit2.Signature(c.author_name, c.author_email)
            oid = self.repo.create_commit(None, sig, sig, message, tree, [base.id])
            return str(oid)

    def blob(self, data: bytes) -> pygit2.Oid:
        """The blob of ``data``, written only if the object store lacks it: libgit2's
        ``create_blob`` deflates the bytes even when the object exists (a 2 MB texture: 10 times
        the hash), and a check-in's textures were mostly written already when they were staged.
        In mirror mode (the farm's own object store) a large blob is written as a loose object
        without compression (:func:`_write_stored_loose`)."""
        h = hashlib.sha1(b"blob %d\0" % len(data))
        h.update(data)
        oid = pygit2.Oid(hex=h.hexdigest())
        with self.lock:
            if self.repo.odb.exists(oid):
                return oid
            if self.config.is_url and len(data) >= STORED_LOOSE_BYTES:
                _write_stored_loose(Path(self.repo.path) / "objects", str(oid), data)
                return oid
            return self.repo.create_blob(data)

    def tree_id(self, sha: str) -> str:
        return str(self.commit(sha).tree_id)

    def update_branch(self, new: str, expected: str, drop: tuple[str, ...] | list[str] = ()) -> list[str]:
        """Move the branch from ``expected`` to ``new`` (a descendant of it), or PushRejected.

        ``drop``: staging refs of the remote (:mod:`bakefarm.vcs.staging`) deleted by the same
        atomic push (mirror mode), so they go exactly when the branch moves and stay for the
        retry when it does not; returns those deleted."""
        if not self.is_ancestor(expected, new):
            raise RepoError(f"refusing to move {self.config.branch} to {new[:12]}: not a descendant of "
                            f"{expected[:12]} (history is never rewritten)")
        with self.lock:
            if self.config.is_url:
                return self._push(new, expected, list(drop))
            self._cas(new, expected)
            return []

    def _git(self, args: list[str], url: str | None = None, options: list[str] = ()) -> subprocess.CompletedProcess:
        """Run the git CLI on this repository; ``url`` (its credentials) goes through the environment."""
        env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_") or k in (
            "GIT_SSH", "GIT_SSH_COMMAND", "GIT_SSL_CAINFO", "GIT_SSL_NO_VERIFY", "GIT_CONFIG_GLOBAL",
            "GIT_CONFIG_NOSYSTEM", "GIT_TRACE", "GIT_CURL_VERBOSE")}
        env.update(GIT_TERMINAL_PROMPT="0", LC_ALL="C", LANGUAGE="C")
        cmd = ["git", "--git-dir", str(self.repo.path), *options]
        if url is not None:
            bare_url, user, password = split_credentials(url)
            if user is not None:
                env.update(BAKEFARM_GIT_USERNAME=user, BAKEFARM_GIT_PASSWORD=password or "")
                cmd += ["-c", "credential.helper=", "-c", f"credential.helper={_CREDENTIAL_HELPER}"]
            args = [bare_url if a == url else a for a in args]
        try:
            return subprocess.run(cmd + args, env=env, capture_output=True, text=True, timeout=GIT_TIMEOUT_S,
                                  stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise RepoError(redact(f"git {args[0]} on {self.config.repo}: no answer after {GIT_TIMEOUT_S:g} s")) \
                from None
        except OSError as e:
            raise RepoError(f"cannot run git ({e}): the farm needs the git command line tool") from None

    def _cas(self, new: str, expected: str) -> None:
        """Local mode: ``git update-ref`` moves the branch only if it is at ``expected`` (under its lock)."""
        name = self.config.branch_ref
        r = self._git(["update-ref", "-m", f"bakefarm: check-in {new[:12]}", name, new, expected])
        if r.returncode != 0:
            text = redact(r.stderr.strip())
            if "cannot lock ref" in text or "but expected" in text:
                raise PushRejected(f"{self.config.branch} moved during the update: {text}")
            raise RepoError(f"update {name} of {self.config.display_repo}: {text}")

    def _push(self, new: str, expected: str, drop: list[str] = (), atomic: bool = True) -> list[str]:
        """Mirror mode: a push the remote applies only if the branch is still at ``expected``;
        returns the refs of ``drop`` deleted (in the same atomic push, or right after it)."""
        ref = self.config.branch_ref
        url = self.config.repo
        atomic = bool(drop) and atomic and self.atomic_push
        deletions = [f":{d}" for d in drop] if atomic else []
        args = ["push", "--porcelain", "--no-verify", *(["--atomic"] if atomic else []),
                f"--force-with-lease={ref}:{expected}", url, f"{new}:{ref}", *deletions]
        r = self._git(args, url=url, options=_NO_DELTAS)
        if atomic and "support --atomic" in r.stderr:
            self.atomic_push = False  # an old server: the branch alone, the staging refs after it
            return self._push(new, expected, drop)
        status = _porcelain_status(r.stdout, ref)
        if status is None:
            text = redact((r.stderr or r.stdout).strip())
            raise RepoError(f"push to {self.config.display_repo}: {text or f'git push exited {r.returncode}'}")
        flag, summary = status
        if flag == "!" and atomic and "atomic push failed" in summary:
            # the branch was not the refused one: a staging ref's deletion was; the branch alone
            return self._push(new, expected, drop, atomic=False)
        if flag == "!":
            # stale info (the branch moved before the push), non-fast-forward, fetch first, or the
            # remote refused under its lock ("cannot lock ref ... but expected ..."): fetch, re-commit
            raise PushRejected(redact(f"{ref}: {summary}" + (f" ({r.stderr.strip()})" if r.stderr.strip() else "")))
        if r.returncode != 0:
            raise RepoError(redact(f"push to {self.config.repo}: {summary}: {r.stderr.strip()}"))
        # the push went through: the tracking ref follows without another fetch
        self.repo.references.create(self.config.tracking_ref(), new, force=True)
        if drop and not atomic:
            try:
                self.set_remote_refs({d: None for d in drop})
            except RepoError as e:  # only a leftover: the next start's first check-in deletes it
                log.info(f"staging refs not deleted after the check-in: {e}", extra={"event": "vcs_staging_left"})
                return []
        return list(drop)

    def set_remote_refs(self, refs: dict[str, str | None]) -> None:
        """Mirror mode: set refs of the remote outside the watched branch (the farm's own staging
        refs) to objects of the mirror, or delete them (None), with force: nothing but the farm
        writes them.  Runs without :attr:`lock` (the git CLI reads objects libgit2 wrote
        already), so reads of the mirror go on meanwhile; any ref refused is a RepoError."""
        if not refs:
            return
        url = self.config.repo
        assert all(not r.startswith("refs/heads/") for r in refs), refs  # never a branch
        r = self._git(["push", "--porcelain", "--no-verify", "--force", url,
                       *[f"{oid or ''}:{ref}" for ref, oid in sorted(refs.items())]], url=url, options=_NO_DELTAS)
        for ref in refs:
            status = _porcelain_status(r.stdout, ref)
            if status is None or status[0] == "!":
                text = redact((status[1] if status else "") + " " + r.stderr.strip()).strip()
                text = text or f"git push exited {r.returncode}"
                raise RepoError(f"push {ref} to {self.config.display_repo}: {text}")

    def remote_refs(self, prefix: str) -> dict[str, str]:
        """Mirror mode: the remote's refs under ``prefix`` (``refs/.../``) -> object id."""
        url = self.config.repo
        r = self._git(["ls-remote", url, f"{prefix}*"], url=url)
        if r.returncode != 0:
            raise RepoError(redact(f"ls-remote {self.config.display_repo}: {r.stderr.strip()}"))
        out = {}
        for line in r.stdout.splitlines():
            oid, _, name = line.partition("\t")
            if name.startswith(prefix):
                out[name] = oid
        return out


def _write_stored_loose(objects: Path, oid: str, data: bytes) -> None:
    """Write a blob as a loose object whose zlib stream is *stored* (level 0), as git writes one
    (a temporary file in its fan-out folder, read-only, renamed into place).  Textures and
    previews are compressed already: deflating them again (libgit2 writes loose objects at zlib
    level 1) took about 80 ms for 2.5 MB here and saved under 1 % (docs/vcs.md, "Pushing ahead");
    git and libgit2 read any zlib stream, and the object id is the same."""
    import tempfile
    import zlib

    folder = objects / oid[:2]
    folder.mkdir(exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix="tmp_obj_")
    try:
        with os.fdopen(fd, "wb") as f:
            z = zlib.compressobj(0)
            f.write(z.compress(b"blob %d\0" % len(data)))
            f.write(z.compress(data))
            f.write(z.flush())
        os.chmod(tmp, 0o444)
        os.replace(tmp, folder / oid[2:])
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _porcelain_status(stdout: str, ref: str) -> tuple[str, str] | None:
    """(flag, summary) of ``ref`` in ``git push --porcelain`` output (None: no line for it).

    Lines are ``<flag>\\t<from>:<to>\\t<summary>``; the flag is ``' '`` (fast-forward), ``'+'``
    (forced), ``'*'`` (new), ``'='`` (up to date), ``'-'`` (deleted) or ``'!'`` (rejected).
    """
    for line in stdout.splitlines():
        parts = line.split("\t")
        if len(parts) >= 3 and len(parts[0]) == 1 and parts[1].endswith(":" + ref):
            return parts[0], "\t".join(parts[2:]).strip()
    return None
