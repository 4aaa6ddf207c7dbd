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
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import pygit2
from pygit2.enums import FileMode

from .config import VcsConfig
from .lfs import for_repo as lfs_of
from .repo import AssetRepo, RepoError

__all__ = ["STAGING_PREFIX", "Staged", "StagedProduct", "Stager", "Staging", "staging_ref"]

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
        self._lock = threading.Lock()  # ``pushed`` is changed by the stager's thread and the watcher's

    @property
    def pushes_ahead(self) -> bool:
        return self.config.is_url and self.config.push_ahead

    def stage(self, folder: str, files: dict[str, bytes]) -> Staged | None:
        """Write one ready product's files (``folder``/name -> bytes) into the object store now:
        compressing them is most of a commit's cost, and the check-in writes only the objects
        the store lacks (:meth:`AssetRepo.blob`), so it only hashes them.  Objects of a product that is then dropped
        stay unreferenced until ``git gc``.  None: the branch has no head yet."""
        head = self.repo.head()
        if head is None:
            return None
        lfs = lfs_of(self.repo)
        stored = lfs.clean_files(head, folder, files)
        with self.repo.lock:
            index = pygit2.Index()
            for name, data in sorted(stored.items()):
                index.add(pygit2.IndexEntry(f"{folder}/{name}", self.repo.blob(data), FileMode.BLOB))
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
        with self._lock:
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
                listed = self.repo.remote_refs(STAGING_PREFIX)
            except RepoError as e:  # the check-in goes on; the next start tries again
                log.info(f"staging refs of the remote not listed: {e}", extra={"event": "vcs_staging_left"})
                listed = {}
            with self._lock:
                self.pushed.update(listed)
        with self._lock:
            return sorted(self.pushed - keep)

    def dropped(self, refs: list[str]) -> None:
        """``refs`` are gone from the remote (deleted with the branch's move)."""
        with self._lock:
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


@dataclass
class StagedProduct:
    """A product the stager has done: its files (the check-in does not fetch them again)."""

    handle: str  # the bake they came from
    files: dict[str, bytes]
    ref: str | None = None  # its staging ref on the remote (pushed ahead), or None
    seconds: float = 0.0  # fetching its result and writing its objects
    push_seconds: float = 0.0  # its share of the push ahead


class Stager:
    """Stages ready products on a thread of its own, so that while an earlier product's
    objects are being pushed the watcher still notices the next bake that ends and checks in a
    complete commit at once.  ``fetch(product, handle) -> (folder, files)`` gets a result.

    :meth:`put` queues products (``ahead``: push them to the remote too); the thread takes all
    that are queued, fetches and writes each, then pushes the ``ahead`` ones in one push.
    :meth:`settle` is the check-in's side: products not started are taken out of the queue (the
    check-in fetches them itself: the same work, with no push of its own), products in progress
    are waited for.  ``threaded=False`` (a watcher stepped by hand: tests, ``--once``) stages in
    the caller's thread, in :meth:`put`."""

    def __init__(self, staging: Staging, fetch: Callable[[str, str], tuple[str, dict[str, bytes]]], *,
                 threaded: bool = True):
        self.staging = staging
        self.fetch = fetch
        self.threaded = threaded
        self._cv = threading.Condition()
        self._queue: list[tuple[str, str, bool]] = []  # (product, bake handle, push ahead)
        self._busy: set[str] = set()  # products being staged now
        self._done: dict[str, StagedProduct] = {}
        self._thread: threading.Thread | None = None
        self._stopped = False

    def put(self, items: list[tuple[str, str, bool]]) -> None:
        if not items:
            return
        if not self.threaded:
            self._stage_batch(items)
            return
        with self._cv:
            self._queue.extend(items)
            if self._thread is None and not self._stopped:
                self._thread = threading.Thread(target=self._run, name="bakefarm-vcs-stager", daemon=True)
                self._thread.start()
            self._cv.notify_all()

    def settle(self, products: set[str]) -> dict[str, StagedProduct]:
        """The staged ``products`` for their check-in (taken out); none of them is staged after this."""
        with self._cv:
            self._queue = [item for item in self._queue if item[0] not in products]
            while self._busy & products:
                self._cv.wait(1.0)  # a push ends within the git timeout (bakefarm.vcs.repo.GIT_TIMEOUT_S)
            return {k: self._done.pop(k) for k in products if k in self._done}

    def forget(self, in_flight: set[str]) -> None:
        """Drop what was staged for products no longer in flight (superseded, failed)."""
        with self._cv:
            for k in [k for k in self._done if k not in in_flight]:
                del self._done[k]

    def held_refs(self) -> set[str]:
        """Staging refs of products staged and not checked in yet (kept by a check-in)."""
        with self._cv:
            return {d.ref for d in self._done.values() if d.ref}

    def stop(self, timeout: float = 30.0) -> None:
        with self._cv:
            self._stopped = True
            self._cv.notify_all()
            thread = self._thread
        if thread is not None:
            thread.join(timeout)

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self._stopped:
                    self._cv.wait()
                if self._stopped:
                    return
                batch, self._queue = self._queue, []
                self._busy = {k for k, _, _ in batch}
            try:
                self._stage_batch(batch)
            except Exception:  # pragma: no cover - _stage_batch reports its own failures
                log.exception("staging failed", extra={"event": "vcs_stage_skipped"})
            finally:
                with self._cv:
                    self._busy = set()
                    self._cv.notify_all()

    def _stage_batch(self, batch: list[tuple[str, str, bool]]) -> None:
        done: dict[str, StagedProduct] = {}
        ahead: dict[str, Staged] = {}
        for k, handle, push in batch:
            t0 = time.monotonic()
            try:
                folder, files = self.fetch(k, handle)
                staged = self.staging.stage(folder, files)
            except Exception as ex:  # the check-in meets it again and reports it
                log.info(f"{k}: not staged ahead of its check-in ({type(ex).__name__}: {ex})",
                         extra={"event": "vcs_stage_skipped", "product": k})
                continue
            done[k] = StagedProduct(handle, files, seconds=time.monotonic() - t0)
            if push and staged is not None:
                ahead[k] = staged
        if ahead and self.staging.pushes_ahead:
            t0 = time.monotonic()
            try:
                refs = self.staging.push_ahead({done[k].handle: s for k, s in ahead.items()})
            except Exception as ex:  # the check-in pushes them itself
                log.info(f"{', '.join(ahead)}: not pushed ahead of the check-in ({type(ex).__name__}: {ex})",
                         extra={"event": "vcs_stage_skipped"})
                refs = {}
            for k in ahead:
                done[k].ref = refs.get(done[k].handle)
                done[k].push_seconds = (time.monotonic() - t0) / len(ahead)
        with self._cv:
            self._done.update(done)
