"""Objects sent ahead of the check-in: a ready product's blobs reach the remote while the other
products of its source commit still bake, so the check-in's push carries only the commit, its
trees and the manifests (docs/vcs.md, "Pushing ahead").

When a product is ready, :meth:`Staging.stage` writes its files into the mirror's object store
as the commit will store them (LFS pointers where ``.gitattributes`` at the head says so) and
makes a tree of them at their paths.  :meth:`Staging.push_ahead` (mirror mode) uploads the LFS
objects of those pointers and pushes each tree to ``refs/bakefarm/staging/<bake>`` of the
remote.  The check-in's own push then finds those refs in the remote's advertisement: ``git
push`` leaves out every object reachable from an advertised ref the mirror has, and a ref that
names a *tree* marks all of its blobs (a commit would not: its tree is only left out when it
is an ancestor of what is pushed, and a staging commit never is one).  The staging refs are
deleted by that same push (``--atomic``): they disappear exactly when the branch moves, and a
rejected push keeps them for the retry.

Only a head start, never a rule: the branch still moves by the compare-and-swap push alone
(:meth:`bakefarm.vcs.repo.AssetRepo.update_branch`), with the commit's parent the head it
fetched; a staging ref is never an ancestor of anything on the branch; a failed staging push
only means the check-in sends those objects itself.  Refs that outlive their product (it was
superseded or found stale, the check-in failed, the watcher was killed) are deleted by the next
check-in, and the first check-in after a start deletes every staging ref the remote lists that
no product in flight holds.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field

import pygit2
from pygit2.enums import FileMode

from .config import VcsConfig
from .lfs import for_repo as lfs_of
from .repo import AssetRepo, RepoError

__all__ = ["STAGING_PREFIX", "Staged", "Staging", "staging_ref"]

log = logging.getLogger("bakefarm.vcs")

#: the farm's namespace on the remote: never a branch, never fetched by clones (``refs/heads``, ``refs/tags``)
STAGING_PREFIX = "refs/bakefarm/staging/"


def staging_ref(name: str) -> str:
    """The staging ref of a bake (its handle, made a valid ref component)."""
    safe = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-")[:100] or "bake"
    return STAGING_PREFIX + safe


@dataclass
class Staged:
    """One product written into the mirror: the tree of its stored files at their paths."""

    tree: str
    head: str  # the head whose .gitattributes chose what is an LFS pointer
    pointers: dict[str, bytes] = field(default_factory=dict)  # path -> LFS pointer text


class Staging:
    def __init__(self, repo: AssetRepo, config: VcsConfig):
        self.repo = repo
        self.config = config
        self.pushed: set[str] = set()  # staging refs this process set on the remote and has not deleted
        self._swept = False

    @property
    def pushes_ahead(self) -> bool:
        return self.config.is_url and self.config.push_ahead

    def stage(self, folder: str, files: dict[str, bytes]) -> Staged | None:
        """Write one ready product's files (``folder``/name -> bytes) into the object store now:
        compressing them is most of a commit's cost, and libgit2 does not write an object it
        already has, so the check-in only hashes them.  Objects of a product that is then dropped
        stay unreferenced until ``git gc``.  None: the branch has no head yet."""
        head = self.repo.head()
        if head is None:
            return None
        lfs = lfs_of(self.repo)
        stored = lfs.clean_files(head, folder, files)
        with self.repo.lock:
            index = pygit2.Index()
            for name, data in sorted(stored.items()):
                index.add(pygit2.IndexEntry(f"{folder}/{name}", self.repo.repo.create_blob(data), FileMode.BLOB))
            tree = str(index.write_tree(self.repo.repo))
        pointers = {f"{folder}/{n}": d for n, d in stored.items() if lfs.tracked(head, f"{folder}/{n}")}
        return Staged(tree, head, pointers)

    def push_ahead(self, staged: dict[str, Staged]) -> dict[str, str]:
        """Mirror mode: each staged product's objects to the remote now, one push for all
        (bake handle -> Staged); returns bake handle -> the staging ref set.  LFS objects are
        uploaded first, so a staging ref never names a pointer whose object the server lacks."""
        if not staged or not self.pushes_ahead:
            return {}
        lfs = lfs_of(self.repo)
        for s in staged.values():
            if s.pointers:
                lfs.upload_for(s.head, s.pointers)
        refs = {name: staging_ref(name) for name in staged}
        self.repo.set_remote_refs({refs[name]: s.tree for name, s in staged.items()})
        self.pushed.update(refs.values())
        return refs

    def to_drop(self, keep: set[str]) -> list[str]:
        """The staging refs a check-in deletes: every one this process pushed, and (first time
        after a start) every one the remote lists, except ``keep`` (products still waiting)."""
        if not self.config.is_url:
            return []
        if not self._swept:
            self._swept = True
            try:
                self.pushed.update(self.repo.remote_refs(STAGING_PREFIX))
            except RepoError as e:  # the check-in goes on; the next start tries again
                log.info(f"staging refs of the remote not listed: {e}", extra={"event": "vcs_staging_left"})
        return sorted(self.pushed - keep)

    def dropped(self, refs: list[str]) -> None:
        """``refs`` are gone from the remote (deleted with the branch's move)."""
        self.pushed.difference_update(refs)

    def delete(self, refs: list[str]) -> None:
        """Delete ``refs`` now (a check-in that moved nothing); a failure leaves them for the next one."""
        if not refs:
            return
        try:
            self.repo.set_remote_refs({r: None for r in refs})
        except RepoError as e:
            log.info(f"staging refs not deleted: {e}", extra={"event": "vcs_staging_left"})
            return
        self.dropped(refs)
