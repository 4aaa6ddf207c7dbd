"""Check-in: the baked files of one source commit go into one commit on the watched branch.

The commit is made on the branch's *current* head (fetched just before), with pygit2 and no
working copy: the head's tree, plus each product's files and its manifest entry, minus the
baked folders of deleted zones and times of day.  Before committing, every product is checked
again against that head: a product whose inputs hash at the head differs from the one it was
baked from is stale and dropped (a newer bake supersedes it); a product whose files are
byte-identical to what the tree holds is left out; with nothing left, no commit is made.

Then the branch is moved -- pushed with a lease on the head it was made on in mirror mode (the
remote compares and swaps), compare-and-swapped in local mode.  A rejection (someone pushed meanwhile) means:
fetch, check again, commit again on the new head, push again, up to ``push_attempts`` times with a growing pause.
History is never
rewritten: the new commit always has the head it was checked against as its only parent.

When there is nothing left to commit because the branch already holds the farm's own check-in
of this source commit -- its push landed, and the watcher was killed before it recorded it --
that check-in is found by its trailers (``Bakefarm-Source-Commit`` and one
``Bakefarm-Inputs-Hash`` per product) and reported as the commit, not as "nothing to check in".

Layout (docs/asset-format.md, "Baked files")::

    baked/<zone>/<tod>/irradiance.exr, irradiance_contact.png, irradiance_section.png, manifest.json
    baked/<zone>/ao.exr, ao_contact.png, ao_section.png, height.exr, height_contact.png, manifest.json
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .changes import Planner, ProductKey, is_farm_commit
from .config import TRAILER_INPUTS, TRAILER_REMOVED, TRAILER_SOURCE, VcsConfig
from .lfs import for_repo as lfs_of
from .repo import AssetRepo, PushRejected, RepoError, parse_trailers
from .staging import Staging

__all__ = ["ProductResult", "CheckinOutcome", "Checkin", "MANIFEST_SCHEMA", "git_blob_id", "manifest_bytes"]

log = logging.getLogger("bakefarm.vcs")

MANIFEST_SCHEMA = "bakefarm.baked/1"
LANDED_LOOKBACK = 500  # first-parent commits searched for a check-in that landed unrecorded


@dataclass
class ProductResult:
    """One baked product ready to be checked in."""

    key: ProductKey
    inputs_hash: str
    source_commit: str
    files: dict[str, bytes]  # file name in the product folder -> bytes
    inputs: dict = field(default_factory=dict)  # the hashed inputs document
    cached: bool = False  # taken from an earlier bake with the same inputs


@dataclass
class CheckinOutcome:
    commit: str | None  # the new commit, None when nothing was committed
    head: str | None  # the head it was made on (or checked against)
    committed: list[ProductKey] = field(default_factory=list)
    stale: list[ProductKey] = field(default_factory=list)  # inputs changed since: dropped
    unchanged: list[ProductKey] = field(default_factory=list)  # bytes equal the tree's
    removed: list[str] = field(default_factory=list)
    attempts: int = 0
    rejections: int = 0
    seconds: float = 0.0
    error: str | None = None
    found_on_branch: bool = False  # ``commit`` is an earlier check-in of these results (pushed, unrecorded)
    # seconds by part, over all attempts: fetch, build (checks and the commit), lfs (uploads), push
    timings: dict[str, float] = field(default_factory=dict)


def git_blob_id(data: bytes) -> str:
    """The git object id of a blob with these bytes (to compare with a tree without writing)."""
    h = hashlib.sha1(b"blob %d\0" % len(data))
    h.update(data)
    return h.hexdigest()


def manifest_bytes(doc: dict) -> bytes:
    return (json.dumps(doc, indent=2, sort_keys=True) + "\n").encode("utf-8")


class Checkin:
    def __init__(self, repo: AssetRepo, planner: Planner, config: VcsConfig, *,
                 before_push: Callable[[int, str], None] | None = None, sleep: Callable[[float], None] = time.sleep):
        self.repo = repo
        self.planner = planner
        self.config = config
        self.before_push = before_push  # test hook: called (attempt, commit) just before each push
        self.sleep = sleep
        self.staging = Staging(repo, config)  # objects pushed ahead of the check-in (watcher._stage)

    # ------------------------------------------------------------------ one attempt
    def _changes(self, head: str, results: list[ProductResult], removals: list[str],
                 out: CheckinOutcome) -> dict[str, bytes | None]:
        c = self.config
        tree = self.repo.tree_of(head)
        changes: dict[str, bytes | None] = {}
        manifests: dict[str, dict] = {}
        out.committed, out.stale, out.unchanged, out.removed = [], [], [], []
        for r in sorted(results, key=lambda r: r.key.sort_key()):
            cur = self.planner.current(head, r.key)
            if cur is None or not cur.ok or cur.inputs_hash != r.inputs_hash:
                out.stale.append(r.key)
                why = ("it no longer exists" if cur is None else
                       f"it does not validate ({cur.error})" if not cur.ok else
                       f"its inputs hash is {cur.inputs_hash[:12]} there")
                log.warning(f"{r.key}: result baked from {r.source_commit[:12]} is stale at {head[:12]} ({why}): "
                            "dropped, a newer bake supersedes it",
                            extra={"event": "vcs_stale", "product": str(r.key)})
                continue
            folder = r.key.folder(c.baked_dir)
            mpath = r.key.manifest_path(c.baked_dir)
            if mpath not in manifests:
                manifests[mpath] = self._read_manifest(tree, r.key)
            entry_old = (manifests[mpath].get("products") or {}).get(r.key.product) or {}
            stored = lfs_of(self.repo).clean_files(head, folder, r.files)  # LFS pointers where .gitattributes says
            same = all(self.repo.entry_id(tree, f"{folder}/{name}") == git_blob_id(data)
                       for name, data in stored.items())
            same = same and set(entry_old.get("files", {})) == set(r.files)
            if same:
                out.unchanged.append(r.key)
                log.info(f"{r.key}: baked bytes equal the tree's at {head[:12]}: nothing to check in",
                         extra={"event": "vcs_unchanged", "product": str(r.key)})
                continue
            for name, data in stored.items():
                if self.repo.entry_id(tree, f"{folder}/{name}") != git_blob_id(data):
                    changes[f"{folder}/{name}"] = data
            for name in entry_old.get("files", {}):
                if name not in r.files:
                    changes[f"{folder}/{name}"] = None
            manifests[mpath].setdefault("products", {})[r.key.product] = {
                "inputs_hash": r.inputs_hash,
                "source_commit": r.source_commit,
                "files": {name: hashlib.sha256(data).hexdigest() for name, data in sorted(r.files.items())},
                "inputs": r.inputs,
            }
            out.committed.append(r.key)
        for mpath, doc in manifests.items():
            if any(k.manifest_path(c.baked_dir) == mpath for k in out.committed):
                changes[mpath] = manifest_bytes(doc)
        for folder in sorted(set(removals)):
            if self.repo.entry_id(tree, folder) is None:
                continue  # nothing there (already removed)
            if not self.planner.removal_still_valid(head, folder):
                log.info(f"{folder}: not removed, its zone or time of day exists again at {head[:12]}",
                         extra={"event": "vcs_removal_dropped"})
                continue
            if any(p == folder or p.startswith(folder + "/") for p in changes):
                continue
            changes[folder] = None
            out.removed.append(folder)
        return changes

    def _read_manifest(self, tree, key: ProductKey) -> dict:
        data = self.repo.read(tree, key.manifest_path(self.config.baked_dir))
        doc: dict = {}
        if data is not None:
            try:
                doc = json.loads(data.decode("utf-8"))
            except (UnicodeDecodeError, ValueError):
                doc = {}
        if not isinstance(doc, dict) or doc.get("schema") != MANIFEST_SCHEMA:
            doc = {}
        doc["schema"] = MANIFEST_SCHEMA
        doc["zone"] = key.zone
        doc["tod"] = key.tod
        doc.setdefault("products", {})
        return doc

    def message(self, source_commit: str, out: CheckinOutcome, results: list[ProductResult]) -> str:
        c = self.config
        by_key = {r.key: r for r in results}
        names = [str(k) for k in out.committed]
        if names:
            subject = "bakefarm: bake " + ", ".join(names)
        else:
            subject = "bakefarm: remove " + ", ".join(out.removed)
        if len(subject) > 72:
            subject = subject[:69] + "..."
        try:
            src = self.repo.describe(source_commit)
        except RepoError:
            src = source_commit[:12]
        lines = [subject, "", f"Baked from {src}"]
        lines.append(f"at quality {c.quality}" + (f", {c.samples} samples" if c.samples else "") + ".")
        for k in out.committed:
            r = by_key[k]
            lines.append(f"- {k}: {len(r.files)} files" + (" (cached result, not baked again)" if r.cached else ""))
        for f in out.removed:
            lines.append(f"- removed {f} (its zone or time of day was deleted)")
        lines += ["", f"{TRAILER_SOURCE}: {source_commit}"]
        lines += [f"{TRAILER_INPUTS}: {by_key[k].inputs_hash} {k}" for k in out.committed]
        lines += [f"{TRAILER_REMOVED}: {f}" for f in out.removed]
        return "\n".join(lines) + "\n"

    def _landed(self, head: str, source_commit: str, results: list[ProductResult], removals,
                out: CheckinOutcome) -> str | None:
        """The farm's check-in of exactly these results on ``head``'s first-parent history, if any.

        Each product left out as unchanged must be named with its inputs hash by a farm commit
        whose ``Bakefarm-Source-Commit`` is ``source_commit`` (and each requested removal by its
        ``Bakefarm-Removed``); the newest such commit is the answer, its products are moved from
        ``unchanged`` to ``committed``.  Anything else (bytes equal by chance, another source) is
        None: truly nothing to check in.
        """
        wanted = {(r.inputs_hash, str(r.key)) for r in results if r.key in out.unchanged}
        if not wanted and not removals:
            return None
        named: set[tuple[str, str]] = set()
        removed: set[str] = set()
        newest = None
        sha: str | None = head
        for _ in range(LANDED_LOOKBACK):
            if sha is None or sha == source_commit:
                break
            commit = self.repo.commit(sha)
            if is_farm_commit(commit, self.config):
                trailers = parse_trailers(commit.message)
                if (TRAILER_SOURCE, source_commit) in trailers:
                    newest = newest or sha
                    named |= {tuple(v.split(None, 1)) for k, v in trailers if k == TRAILER_INPUTS}
                    removed |= {v for k, v in trailers if k == TRAILER_REMOVED}
            sha = self.repo.first_parent(sha)
        if newest is None or not wanted <= named or not set(removals) <= removed | set(out.removed):
            return None
        out.committed, out.unchanged = list(out.unchanged), []
        out.removed = sorted(set(removals))
        log.info(f"the check-in of {source_commit[:12]} is already on {self.config.branch} as {newest[:12]} "
                 "(its push landed before it was recorded)", extra={"event": "vcs_found_checkin"})
        return newest

    # ------------------------------------------------------------------ the loop
    def run(self, source_commit: str, results: list[ProductResult], removals: list[str] = (), *,
            keep: set[str] = frozenset()) -> CheckinOutcome:
        """Commit and push (with retries); see the module docstring.  The staging refs this
        process pushed (:mod:`.staging`), except ``keep`` (products still waiting), are deleted
        by the push that moves the branch, or after a check-in that moves nothing."""
        c = self.config
        t0 = time.monotonic()
        out = CheckinOutcome(None, None)
        spent = out.timings
        for part in ("fetch", "build", "lfs", "push"):
            spent[part] = 0.0
        drop = self.staging.to_drop(set(keep))
        for attempt in range(1, c.push_attempts + 1):
            out.attempts = attempt
            t = time.monotonic()
            head = self.repo.fetch()
            spent["fetch"] += time.monotonic() - t
            out.head = head
            if head is None:
                out.error = f"branch {c.branch} does not exist"
                break
            t = time.monotonic()
            changes = self._changes(head, list(results), list(removals), out)
            if not changes:
                out.commit = self._landed(head, source_commit, results, removals, out)
                out.found_on_branch = out.commit is not None
                spent["build"] += time.monotonic() - t
                self.staging.delete(drop)
                break
            commit = self.repo.make_commit(head, changes, self.message(source_commit, out, results))
            spent["build"] += time.monotonic() - t
            if self.before_push is not None:
                self.before_push(attempt, commit)
            t = time.monotonic()
            lfs_of(self.repo).upload_for(head, changes)  # the LFS objects are on the server before the branch moves
            spent["lfs"] += time.monotonic() - t
            t = time.monotonic()
            try:
                deleted = self.repo.update_branch(commit, head, drop=drop)
            except PushRejected as e:
                spent["push"] += time.monotonic() - t
                out.rejections += 1
                log.warning(f"check-in {commit[:12]} on {head[:12]} rejected ({e}); fetching and committing again "
                            f"(attempt {attempt}/{c.push_attempts})", extra={"event": "vcs_push_rejected"})
                if attempt < c.push_attempts:
                    self.sleep(c.push_backoff_s * (2 ** (attempt - 1)))
                continue
            spent["push"] += time.monotonic() - t
            self.staging.dropped(deleted)
            out.commit = commit
            break
        else:
            out.error = f"push rejected {out.rejections} times"
        out.seconds = time.monotonic() - t0
        return out
