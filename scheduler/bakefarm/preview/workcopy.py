"""The artist's clone of the asset repository, through the git command line.

The artist's git is the authority on their working copy (their config, hooks, sparse checkout,
identity), so every operation here is the ``git`` command they would type, never libgit2 writing
their index.  What a preview needs from it:

- where the clone is and its HEAD commit; files and tree ids at HEAD (``git cat-file --batch``);
- the zones with edits: tracked changes and untracked files under ``zones/`` (``git status``);
- keeping preview files out of commits: a file a preview rewrote that HEAD tracks gets the
  index's ``skip-worktree`` bit (``git status``, ``git add -A`` and ``git commit -a`` pass it
  by); a file only a preview wrote is listed in ``.git/info/exclude`` (untracked and ignored);
- restoring files to HEAD's version (``git checkout HEAD -- paths``, after clearing the bit).
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterable, Sequence
from pathlib import Path

from ..cli_errors import CliError, one_line

__all__ = ["WorkCopy", "GitError", "EXCLUDE_BEGIN", "EXCLUDE_END"]

GIT_TIMEOUT_S = 600.0
EXCLUDE_BEGIN = "# >>> bakefarm preview: files only a local preview wrote (`bakefarm preview --discard` removes them)"
EXCLUDE_END = "# <<< bakefarm preview"


class GitError(CliError):
    """A git command the preview needed failed (exit code 1, one line)."""


class WorkCopy:
    """A non-bare clone: ``root`` is its top folder; ``zones_dir`` / ``baked_dir`` as in docs/vcs.md."""

    def __init__(self, root: Path, zones_dir: str = "zones", baked_dir: str = "baked"):
        self.root = Path(root)
        self.zones_dir = zones_dir
        self.baked_dir = baked_dir

    # ------------------------------------------------------------------ finding it
    @classmethod
    def find(cls, start: Path | str, zones_dir: str = "zones", baked_dir: str = "baked") -> WorkCopy:
        """The clone ``start`` is inside, or a one-line error saying where to run the command."""
        start = Path(start).absolute()
        if not start.is_dir():
            raise CliError(f"preview: {start} is not a folder")
        r = _run(["git", "rev-parse", "--is-inside-work-tree", "--show-toplevel"], start)
        lines = r.stdout.split("\n")
        if r.returncode != 0 or not lines or lines[0].strip() != "true":
            raise CliError(f"preview: {start} is not inside a git clone of the asset repository: run "
                           "`bakefarm preview` in your clone (the folder with zones/ and baked/), or pass --repo DIR")
        root = Path(lines[1].strip())
        wc = cls(root, zones_dir, baked_dir)
        if not (root / zones_dir).is_dir():
            raise CliError(f"preview: {root} has no {zones_dir}/ folder: is it a clone of the asset repository?")
        return wc

    # ------------------------------------------------------------------ running git
    def git(self, *args: str, check: bool = True, stdin: str | None = None,
            env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
        r = _run(["git", *args], self.root, stdin=stdin, env=env)
        if check and r.returncode != 0:
            raise GitError(f"git {args[0]} in {self.root} failed: {one_line(r.stderr or r.stdout) or r.returncode}")
        return r

    def head(self) -> str | None:
        """HEAD's commit id (None in a clone without a commit)."""
        r = self.git("rev-parse", "--verify", "--quiet", "HEAD^{commit}", check=False)
        if r.returncode != 0:
            return None
        return r.stdout.strip() or None

    def git_path(self, name: str) -> Path:
        """``.git/<name>`` of this working tree (``git rev-parse --git-path``: right for worktrees too)."""
        p = Path(self.git("rev-parse", "--git-path", name).stdout.strip())
        return p if p.is_absolute() else self.root / p

    # ------------------------------------------------------------------ HEAD's objects
    def _batch(self, specs: Sequence[str], *, contents: bool) -> dict[str, tuple[str, str, bytes | None] | None]:
        """``git cat-file --batch[-check]`` of ``rev:path`` specs: (oid, type, bytes) or None if missing."""
        if not specs:
            return {}
        mode = "--batch" if contents else "--batch-check"
        proc = subprocess.run(["git", "cat-file", mode], cwd=self.root, input=("\n".join(specs) + "\n").encode(),
                              capture_output=True, timeout=GIT_TIMEOUT_S, env=_env())
        if proc.returncode != 0:
            raise GitError(f"git cat-file in {self.root} failed: {one_line(proc.stderr.decode(errors='replace'))}")
        out: dict[str, tuple[str, str, bytes | None] | None] = {}
        data, pos = proc.stdout, 0
        for spec in specs:
            end = data.index(b"\n", pos)
            header = data[pos:end].decode()
            pos = end + 1
            parts = header.split()
            if len(parts) < 3 or parts[-1] == "missing" or parts[1] not in ("blob", "tree", "commit", "tag"):
                out[spec] = None
                continue
            oid, kind, size = parts[0], parts[1], int(parts[2])
            body = None
            if contents:
                body = data[pos:pos + size]
                pos += size + 1
            out[spec] = (oid, kind, body)
        return out

    def read(self, rev: str, paths: Iterable[str]) -> dict[str, bytes | None]:
        """Blob bytes of ``paths`` at ``rev`` (None: no such file there)."""
        paths = list(dict.fromkeys(paths))
        got = self._batch([f"{rev}:{p}" for p in paths], contents=True)
        return {p: (v[2] if v is not None and v[1] == "blob" else None)
                for p, v in ((p, got[f"{rev}:{p}"]) for p in paths)}

    def object_ids(self, specs: Iterable[str]) -> dict[str, str | None]:
        """Object ids of ``rev:path`` specs (None: missing)."""
        specs = list(dict.fromkeys(specs))
        got = self._batch(specs, contents=False)
        return {s: (v[0] if v is not None else None) for s, v in got.items()}

    # ------------------------------------------------------------------ the working copy
    def edited_zones(self) -> set[str]:
        """Zones with a tracked edit (staged or not, deletions too) or an untracked file (not an
        ignored one) under ``zones/``, against HEAD."""
        r = self.git("status", "--porcelain=v1", "-z", "--untracked-files=all", "--", self.zones_dir)
        zones: set[str] = set()
        entries = r.stdout.split("\0")
        i = 0
        pre = self.zones_dir.rstrip("/") + "/"
        while i < len(entries):
            e = entries[i]
            i += 1
            if len(e) < 4:
                continue
            status, path = e[:2], e[3:]
            paths = [path]
            if "R" in status or "C" in status:  # a rename: the next entry is the old name
                paths.append(entries[i])
                i += 1
            for p in paths:
                if p.startswith(pre) and "/" in p[len(pre):]:
                    zones.add(p[len(pre):].split("/", 1)[0])
        return zones

    def tracked(self, paths: Iterable[str]) -> set[str]:
        """Which of ``paths`` the index has (files HEAD tracks, unless the artist staged a removal)."""
        paths = list(paths)
        if not paths:
            return set()
        r = self.git("ls-files", "-z", "--", *paths)
        return {p for p in r.stdout.split("\0") if p}

    def skip_worktree(self, paths: Iterable[str], on: bool) -> None:
        """Set or clear the index's skip-worktree bit: git leaves a preview's file out of
        ``git status``, ``git add -A`` and ``git commit -a`` while it is set."""
        paths = sorted(set(paths))
        if paths:
            self.git("update-index", "--skip-worktree" if on else "--no-skip-worktree", "--", *paths)

    def set_excluded(self, paths: Iterable[str]) -> None:
        """Make the bakefarm block of ``.git/info/exclude`` list exactly ``paths`` (files only a
        preview wrote: never added by ``git add -A``, never in ``git status``)."""
        path = self.git_path("info/exclude")
        text = path.read_text(encoding="utf-8") if path.is_file() else ""
        kept, inside = [], False
        for line in text.splitlines():
            if line == EXCLUDE_BEGIN:
                inside = True
            elif line == EXCLUDE_END:
                inside = False
            elif not inside:
                kept.append(line)
        wanted = sorted(set(paths))
        if wanted:
            kept += [EXCLUDE_BEGIN, *("/" + _escape(p) for p in wanted), EXCLUDE_END]
        new = "\n".join(kept) + ("\n" if kept else "")
        if new != text:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(path.name + ".bakefarm-tmp")
            tmp.write_text(new, encoding="utf-8")
            os.replace(tmp, path)

    def restore(self, paths: Iterable[str]) -> None:
        """Put HEAD's version of ``paths`` (all tracked at HEAD) back in the working copy and index."""
        paths = sorted(set(paths))
        if paths:
            self.skip_worktree(paths, False)
            self.git("checkout", "HEAD", "--", *paths)


def _escape(path: str) -> str:
    """A path as a literal gitignore pattern."""
    out = []
    for ch in path:
        if ch in "*?[]\\!# ":
            out.append("\\" + ch)
        else:
            out.append(ch)
    return "".join(out)


def _env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    # git's messages in English (they are shown and matched); no password prompt from commands
    # that read the clone (``git pull`` passes its own GIT_TERMINAL_PROMPT: it may ask for one)
    env.update(GIT_TERMINAL_PROMPT="0", LC_ALL="C", LANGUAGE="C")
    env.pop("GIT_DIR", None)
    env.pop("GIT_WORK_TREE", None)
    if extra:
        env.update(extra)
    return env


def _run(cmd: list[str], cwd: Path, *, stdin: str | None = None,
         env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(cmd, cwd=str(cwd), capture_output=True, text=True, input=stdin,
                              stdin=None if stdin is not None else subprocess.DEVNULL,
                              timeout=GIT_TIMEOUT_S, env=_env(env))
    except FileNotFoundError:
        raise CliError("preview: the git command line tool is not installed (it is needed to read your clone)") \
            from None
    except subprocess.TimeoutExpired:
        raise GitError(f"{' '.join(cmd[:2])} in {cwd}: no answer after {GIT_TIMEOUT_S:g} s") from None
