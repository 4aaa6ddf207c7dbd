"""Preview results in the working copy: written where the check-in puts them, recorded, discarded.

A result lands exactly where the engine reads the checked-in bake (docs/vcs.md, "Check-in"):
``baked/<zone>/<tod>/irradiance.exr`` or ``baked/<zone>/{ao,height}.exr``, with its contact sheet
and section beside it, and the folder's ``manifest.json`` last.  Every file goes to a temporary
file in the same folder and is renamed over the old one (``os.replace``), so the engine sees the
old file or the new one, never half of one.  The manifest entry of the product is the check-in's
(``inputs_hash``, ``files``, ``inputs``) plus ``local_preview``: ``base_commit``, ``region``,
``quality``, ``bake_id``, ``submitted_by``.

What a preview wrote is recorded in ``.git/bakefarm/preview/state.json`` before the file is
replaced (path, whether HEAD tracks it, the sha256 of each version written), so ``--discard``
restores exactly those files -- HEAD's version (``git checkout HEAD -- paths``) or, for a file
HEAD does not have, removal -- and leaves everything else alone.  A file changed since a preview
wrote it (not by a preview) is left as it is and named.  While a preview is in place its files
are kept out of commits (:mod:`.workcopy`: skip-worktree, info/exclude).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from ..farm_cli import download_outputs
from ..vcs.changes import ProductKey, texture_name
from ..vcs.checkin import MANIFEST_SCHEMA, git_blob_id, manifest_bytes
from .workcopy import WorkCopy

__all__ = ["STATE_SCHEMA", "PreviewState", "result_files", "write_result", "discard", "DiscardReport"]

STATE_SCHEMA = "bakefarm.preview-state/1"


def _sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except FileNotFoundError:
        return None


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.bakefarm-{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class PreviewState:
    """``.git/bakefarm/preview/state.json``: the files previews wrote and the products in place."""

    def __init__(self, wc: WorkCopy):
        self.wc = wc
        self.dir = wc.git_path("bakefarm/preview")
        self.path = self.dir / "state.json"
        self.files: dict[str, dict] = {}
        self.products: dict[str, dict] = {}
        if self.path.is_file():
            try:
                doc = json.loads(self.path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                doc = {}
            if isinstance(doc, dict) and doc.get("schema") == STATE_SCHEMA:
                self.files = dict(doc.get("files") or {})
                self.products = dict(doc.get("products") or {})

    def save(self) -> None:
        doc = {"schema": STATE_SCHEMA, "files": self.files, "products": self.products}
        _atomic_write(self.path, (json.dumps(doc, indent=2, sort_keys=True) + "\n").encode())

    def record(self, rel: str, sha256: str, tracked: bool) -> None:
        f = self.files.setdefault(rel, {"tracked": tracked, "written": []})
        f["tracked"] = bool(f.get("tracked")) or tracked
        if sha256 not in f["written"]:
            f["written"].append(sha256)

    def pictures_dir(self, key: ProductKey) -> Path:
        """Where the difference pictures of ``key`` go (inside .git: never committed)."""
        return self.dir / key.zone / (key.tod or "geom")

    def hide(self) -> None:
        """Keep every recorded file out of commits (tracked: skip-worktree; others: excluded)."""
        tracked = self.wc.tracked(self.files)
        self.wc.skip_worktree(tracked, True)
        self.wc.set_excluded(p for p in self.files if p not in tracked)


def result_files(product: str) -> dict[str, str]:
    """{farm output path: file name in the product's baked folder}: what a check-in takes."""
    return {texture_name(product): texture_name(product),
            f"previews/{product}_contact.png": f"{product}_contact.png",
            f"previews/{product}_section.png": f"{product}_section.png"}


def _manifest_base(wc: WorkCopy, key: ProductKey, head: str) -> dict:
    """The folder's manifest to add the entry to: the working copy's, else HEAD's, else new."""
    rel = key.manifest_path(wc.baked_dir)
    doc = None
    for data in ((wc.root / rel).read_bytes() if (wc.root / rel).is_file() else None, wc.read(head, [rel])[rel]):
        if data is None:
            continue
        try:
            d = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            continue
        if isinstance(d, dict) and d.get("schema") == MANIFEST_SCHEMA:
            doc = d
            break
    doc = doc or {}
    doc.update(schema=MANIFEST_SCHEMA, zone=key.zone, tod=key.tod)
    doc.setdefault("products", {})
    return doc


def write_result(client, wc: WorkCopy, state: PreviewState, key: ProductKey, bake: dict, *, head: str,
                 quality: str, region: list[float] | None, inputs_doc: dict, inputs_key: str) -> list[Path]:
    """Download a finished bake's texture and previews into the product's baked folder, then its
    manifest entry marked ``local_preview``; returns the files written (manifest last)."""
    wanted = result_files(key.product)
    have = {o["path"]: o for o in bake.get("outputs", []) if o["path"] in wanted}
    if texture_name(key.product) not in have:
        raise RuntimeError(f"preview {key}: bake {bake['bake_id']} has no {texture_name(key.product)} among its "
                           "outputs")
    folder_rel = key.folder(wc.baked_dir)
    folder = wc.root / folder_rel
    rels = [f"{folder_rel}/{wanted[p]}" for p in have] + [key.manifest_path(wc.baked_dir)]
    tracked = wc.tracked(rels)
    for p, o in have.items():  # recorded before the file is replaced: --discard finds it even if we stop here
        state.record(f"{folder_rel}/{wanted[p]}", o["sha256"], f"{folder_rel}/{wanted[p]}" in tracked)
    doc = _manifest_base(wc, key, head)
    doc["products"][key.product] = {
        "inputs_hash": inputs_key,
        "files": {wanted[p]: o["sha256"] for p, o in sorted(have.items(), key=lambda kv: wanted[kv[0]])},
        "inputs": inputs_doc,
        "local_preview": {"base_commit": head, "region": region, "quality": quality, "bake_id": bake["bake_id"],
                          "submitted_by": bake.get("submitted_by")},
    }
    manifest = manifest_bytes(doc)
    mrel = key.manifest_path(wc.baked_dir)
    state.record(mrel, hashlib.sha256(manifest).hexdigest(), mrel in tracked)
    state.products[str(key)] = {"base_commit": head, "quality": quality, "bake_id": bake["bake_id"],
                                "region": region, "inputs_hash": inputs_key}
    state.save()
    written = download_outputs(client, {"outputs": list(have.values())}, folder,
                               only={p: wanted[p] for p in have})
    _atomic_write(wc.root / mrel, manifest)  # the manifest last: it names the files beside it
    state.hide()
    return [*written, wc.root / mrel]


@dataclass
class DiscardReport:
    restored: list[str] = field(default_factory=list)  # back to HEAD's version
    removed: list[str] = field(default_factory=list)  # only a preview had them
    kept: list[str] = field(default_factory=list)  # changed since a preview wrote them: left alone
    products: list[str] = field(default_factory=list)


def discard(wc: WorkCopy, state: PreviewState | None = None) -> DiscardReport:
    """Undo every preview (see the module docstring); the state is emptied."""
    state = state or PreviewState(wc)
    rep = DiscardReport(products=sorted(state.products))
    head = wc.head()
    at_head = wc.object_ids(f"{head}:{p}" for p in state.files) if head else {}
    restore, folders = [], set()
    for rel, info in sorted(state.files.items()):
        path = wc.root / rel
        folders.add(path.parent)
        for stray in path.parent.glob(f"{path.name}.part"):  # a download cut short
            stray.unlink(missing_ok=True)
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            data = None
        head_oid = at_head.get(f"{head}:{rel}")
        ours = data is None or hashlib.sha256(data).hexdigest() in info.get("written", [])
        if head_oid is not None:
            if data is not None and git_blob_id(data) == head_oid:
                continue  # already HEAD's version
            if ours:
                restore.append(rel)
            else:
                rep.kept.append(rel)
        elif data is not None:
            if ours:
                path.unlink()
                rep.removed.append(rel)
            else:
                rep.kept.append(rel)
    wc.skip_worktree(wc.tracked(state.files), False)
    wc.restore(restore)
    rep.restored = restore
    wc.set_excluded([])
    baked = (wc.root / wc.baked_dir).resolve()
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):  # folders only a preview made
        f = folder.resolve()
        while f != baked and baked in f.parents and f.is_dir() and not any(f.iterdir()):
            f.rmdir()
            f = f.parent
    state.files, state.products = {}, {}
    if state.dir.is_dir():
        for p in state.dir.iterdir():  # the difference pictures
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
    state.save()
    return rep
