"""Planning: which products a commit affects, and each product's inputs hash (docs/vcs.md).

A **product** is one baked file set: ``(zone, tod, "irradiance")`` for every time of day of a
zone, plus ``(zone, None, "ao")`` and ``(zone, None, "height")``.  Its **inputs hash** is the
farm's one inputs key, :func:`bakefarm.farm.inputs.inputs_key` (its module lists what it
covers), so a bake the watcher submits and one submitted with ``bakefarm submit`` dedupe against
each other.  A geometry change affects every time of day of its zone and its AO and height map,
one lighting file that time of day only, and a zone.toml edit exactly the products whose
settings it touches.

:class:`Planner` turns the changed paths between two commits into affected products: only
zones with a changed path under ``zones/<zone>/`` are looked at, and in those the products
whose inputs hash (or validation error) differs between the two commits.  A new zone brings
all its products; a deleted zone or lighting file the removal of its baked folder.
:meth:`Planner.plan_tree` plans a tree from scratch (first start, force-push): every product
whose hash differs from the one in its checked-in manifest.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

from ..farm.inputs import INPUTS_SCHEMA, default_baker_version, inputs_hash, product_inputs
from ..zones import NAME_RE, AssetError, load_lighting, load_zone, validate_name
from .config import TRAILER_SOURCE, VcsConfig
from .lfs import for_repo as lfs_of
from .repo import AssetRepo, parse_trailers

__all__ = ["ProductKey", "ProductState", "CommitPlan", "Planner", "product_inputs", "inputs_hash",
           "INPUTS_SCHEMA", "baker_version", "is_farm_commit", "texture_name"]

log = logging.getLogger("bakefarm.vcs")

PRODUCT_ORDER = {"irradiance": 0, "ao": 1, "height": 2}


def baker_version(config: VcsConfig | None = None) -> str:
    """The baker version that goes into every inputs hash: ``config.baker_version``, else the
    package version (the C++ baker and the scheduler are released together)."""
    if config is not None and config.baker_version:
        return config.baker_version
    return default_baker_version()


def texture_name(product: str) -> str:
    return {"irradiance": "irradiance.exr", "ao": "ao.exr", "height": "height.exr"}[product]


@dataclass(frozen=True, order=True)
class ProductKey:
    zone: str
    tod: str | None
    product: str

    def __str__(self) -> str:
        return f"{self.zone}/{self.tod}/{self.product}" if self.tod else f"{self.zone}/{self.product}"

    @classmethod
    def parse(cls, text: str) -> ProductKey:
        parts = text.split("/")
        if len(parts) == 3:
            return cls(parts[0], parts[1], parts[2])
        if len(parts) == 2:
            return cls(parts[0], None, parts[1])
        raise ValueError(f"not a product key: {text!r}")

    def sort_key(self):
        return (self.zone, PRODUCT_ORDER.get(self.product, 9), self.tod or "")

    def folder(self, baked_dir: str) -> str:
        """Where the product's files go: ``baked/<zone>/<tod>`` or ``baked/<zone>``."""
        return f"{baked_dir}/{self.zone}/{self.tod}" if self.tod else f"{baked_dir}/{self.zone}"

    def texture_path(self, baked_dir: str) -> str:
        return f"{self.folder(baked_dir)}/{texture_name(self.product)}"

    def manifest_path(self, baked_dir: str) -> str:
        return f"{self.folder(baked_dir)}/manifest.json"


@dataclass
class ProductState:
    """A product at one commit: its inputs hash, or the validation error that stops it."""

    key: ProductKey
    inputs_hash: str | None
    error: str | None = None
    doc: dict = field(default_factory=dict)  # the hashed document (goes into the manifest)
    zone_tree: str | None = None  # oid of zones/<zone> at that commit

    @property
    def ok(self) -> bool:
        return self.error is None and self.inputs_hash is not None

    def same(self, other: ProductState | None) -> bool:
        return other is not None and self.inputs_hash == other.inputs_hash and self.error == other.error


@dataclass
class CommitPlan:
    """What one commit changes: affected products (with hash or error), removed baked folders."""

    commit: str
    base: str | None
    products: dict[ProductKey, ProductState] = field(default_factory=dict)
    removed: list[str] = field(default_factory=list)
    why: dict[ProductKey, str] = field(default_factory=dict)
    from_tree: bool = False

    @property
    def empty(self) -> bool:
        return not self.products and not self.removed


def is_farm_commit(commit, config: VcsConfig) -> bool:
    """The farm's own check-ins: author AND committer are the farm's identity AND the message
    carries a ``Bakefarm-Source-Commit`` trailer.  (A human commit with only one of those is a
    human commit.)"""
    who = (config.author_name, config.author_email)
    if (commit.author.name, commit.author.email) != who or (commit.committer.name, commit.committer.email) != who:
        return False
    return any(k == TRAILER_SOURCE for k, _ in parse_trailers(commit.message))


class Planner:
    """Products of the zones of a commit, their hashes, and the plan between two commits."""

    def __init__(self, repo: AssetRepo, config: VcsConfig):
        self.repo = repo
        self.config = config
        self.baker = baker_version(config)
        self._cache: dict[tuple[str, str], dict[ProductKey, ProductState]] = {}
        self._lock = threading.Lock()
        self.zones_root = Path(config.work_dir) / "zones"

    # ------------------------------------------------------------------ trees -> folders
    def zone_tree(self, commit: str | None, zone: str) -> str | None:
        tree = self.repo.tree_of(commit)
        oid = self.repo.entry_id(tree, f"{self.config.zones_dir}/{zone}")
        if oid is None:
            return None
        obj = self.repo.entry(tree, f"{self.config.zones_dir}/{zone}")
        if obj is None or obj.type_str != "tree":
            return None
        return oid

    def zones(self, commit: str | None) -> list[str]:
        """Zone folders (with a zone.toml) of a commit."""
        tree = self.repo.tree_of(commit)
        out = []
        for name, kind, _ in self.repo.list_dir(tree, self.config.zones_dir):
            if kind == "tree" and self.repo.entry_id(tree, f"{self.config.zones_dir}/{name}/zone.toml"):
                out.append(name)
        return out

    def materialise(self, commit: str, zone: str) -> Path:
        """``<work>/zones/<zone>-<zone tree oid>/<zone>``: the zone's files at that commit (made once)."""
        oid = self.zone_tree(commit, zone)
        if oid is None:
            raise KeyError(f"no zone {zone} at {commit[:12]}")
        return self.materialise_tree(oid, zone)

    def materialise_tree(self, tree_oid: str, zone: str) -> Path:
        """``<work>/zones/<zone>-<tree oid>/zones/<zone>``: a parent called ``zones`` makes the
        validator name files as in the repository (``zones/harbour/lighting/noon.toml``)."""
        final = self.zones_root / f"{zone}-{tree_oid}"  # equal trees of two zones are two folders
        if (final / ".complete").is_file():
            return final / "zones" / zone
        self.zones_root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=self.zones_root, prefix=f".{tree_oid[:12]}."))
        try:
            tree = self.repo.repo.get(tree_oid)
            for rel, blob, _mode in self.repo.walk_files(tree):
                dest = tmp / "zones" / zone / rel
                dest.parent.mkdir(parents=True, exist_ok=True)
                dest.write_bytes(self.repo.blob_bytes(blob))
            # geometry stored in Git LFS: pointers replaced by their objects (bakefarm.vcs.lfs)
            lfs_of(self.repo).smudge_folder(tmp / "zones" / zone, f"{self.config.zones_dir}/{zone}")
            (tmp / ".complete").write_text(tree_oid + "\n")
            try:
                os.rename(tmp, final)
            except OSError:  # made concurrently (or left over): keep the complete one
                if not (final / ".complete").is_file():
                    shutil.rmtree(final, ignore_errors=True)
                    os.rename(tmp, final)
                else:
                    shutil.rmtree(tmp, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return final / "zones" / zone

    def _message(self, e: Exception) -> str:
        """The validator's message with repository paths (``zones_dir`` may not be ``zones``)."""
        text = str(e)
        if self.config.zones_dir != "zones" and text.startswith("zones/"):
            text = self.config.zones_dir + text[len("zones"):]
        return text

    # ------------------------------------------------------------------ products of a zone
    def lighting_names(self, commit: str | None, zone: str) -> list[str]:
        tree = self.repo.tree_of(commit)
        return [n[:-5] for n, kind, _ in self.repo.list_dir(tree, f"{self.config.zones_dir}/{zone}/lighting")
                if kind == "blob" and n.endswith(".toml")]

    def zone_products(self, commit: str | None, zone: str) -> dict[ProductKey, ProductState]:
        """Every product of ``zone`` at ``commit`` ({} when the zone does not exist there)."""
        if commit is None:
            return {}
        oid = self.zone_tree(commit, zone)
        zone_toml = f"{self.config.zones_dir}/{zone}/zone.toml"
        if oid is None or self.repo.entry_id(self.repo.tree_of(commit), zone_toml) is None:
            return {}
        with self._lock:
            hit = self._cache.get((zone, oid))
        if hit is not None:
            return hit
        out = self._compute(commit, zone, oid)
        with self._lock:
            if len(self._cache) > 512:
                self._cache.clear()
            self._cache[(zone, oid)] = out
        return out

    def _compute(self, commit: str, zone_name: str, oid: str) -> dict[ProductKey, ProductState]:
        c = self.config
        tods = self.lighting_names(commit, zone_name)
        keys = [ProductKey(zone_name, t, "irradiance") for t in tods] + \
               [ProductKey(zone_name, None, "ao"), ProductKey(zone_name, None, "height")]
        out: dict[ProductKey, ProductState] = {}
        why_zone = validate_name(zone_name, "zone name")
        if why_zone:
            for k in keys:
                out[k] = ProductState(k, None, f"{c.zones_dir}/{zone_name}: {why_zone}", zone_tree=oid)
            return out
        folder = self.materialise_tree(oid, zone_name)
        try:
            zone = load_zone(folder)
            zone.samples(c.quality)
        except (AssetError, ValueError) as e:
            msg = self._message(e)
            for k in keys:
                out[k] = ProductState(k, None, msg, zone_tree=oid)
            return out
        for k in keys:
            try:
                lighting = None
                if k.product == "irradiance":
                    why = validate_name(k.tod, "time-of-day name")
                    if why:
                        raise AssetError(f"{c.zones_dir}/{zone_name}/lighting/{k.tod}.toml", "name", why)
                    lighting = load_lighting(zone, k.tod)
                doc = product_inputs(zone, lighting, k.product, quality=c.quality, samples=c.samples,
                                     baker=self.baker)
                out[k] = ProductState(k, inputs_hash(doc), None, doc, oid)
            except (AssetError, ValueError) as e:
                out[k] = ProductState(k, None, self._message(e), zone_tree=oid)
        return out

    # ------------------------------------------------------------------ baked state
    def baked_manifest(self, commit: str | None, key: ProductKey) -> dict | None:
        data = self.repo.read(self.repo.tree_of(commit), key.manifest_path(self.config.baked_dir))
        if data is None:
            return None
        try:
            doc = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            return None
        return doc if isinstance(doc, dict) else None

    def baked_hash(self, commit: str | None, key: ProductKey) -> str | None:
        """The inputs hash the tree's manifest records for ``key`` (None: not baked)."""
        doc = self.baked_manifest(commit, key)
        if not doc:
            return None
        entry = (doc.get("products") or {}).get(key.product)
        if not isinstance(entry, dict):
            return None
        h = entry.get("inputs_hash")
        return h if isinstance(h, str) else None

    def baked_folders(self, commit: str | None) -> dict[str, list[str]]:
        """{zone: [tod folders]} under ``baked/`` of a commit."""
        tree = self.repo.tree_of(commit)
        out: dict[str, list[str]] = {}
        for name, kind, _ in self.repo.list_dir(tree, self.config.baked_dir):
            if kind != "tree":
                continue
            out[name] = [n for n, k, _ in self.repo.list_dir(tree, f"{self.config.baked_dir}/{name}") if k == "tree"]
        return out

    # ------------------------------------------------------------------ plans
    def touched_zones(self, paths: list[str]) -> list[str]:
        pre = self.config.zones_dir + "/"
        zones = set()
        for p in paths:
            if p.startswith(pre):
                rest = p[len(pre):]
                if "/" in rest:
                    zones.add(rest.split("/", 1)[0])
        return sorted(zones)

    def plan_diff(self, old: str, new: str) -> CommitPlan:
        """Products whose inputs differ between ``old`` and ``new`` (diffing only the touched zones)."""
        plan = CommitPlan(new, old)
        paths = self.repo.changed_paths(old, new)
        baked = self.config.baked_dir
        for zone in self.touched_zones(paths):
            before = self.zone_products(old, zone)
            after = self.zone_products(new, zone)
            zone_paths = [p for p in paths if p.startswith(f"{self.config.zones_dir}/{zone}/")]
            shown = ", ".join(zone_paths[:4]) + (f" (+{len(zone_paths) - 4})" if len(zone_paths) > 4 else "")
            for k, st in after.items():
                prev = before.get(k)
                if st.same(prev):
                    continue
                plan.products[k] = st
                plan.why[k] = ("new " if prev is None else "") + shown
            if not after and before:
                plan.removed.append(f"{baked}/{zone}")
            else:
                for k in before:
                    if k not in after and k.tod:
                        plan.removed.append(k.folder(baked))
        plan.removed = sorted(set(plan.removed))
        return plan

    def plan_tree(self, head: str) -> CommitPlan:
        """Everything whose checked-in manifest does not match its inputs hash, and baked folders
        of zones or times of day that no longer exist."""
        plan = CommitPlan(head, None, from_tree=True)
        zones = self.zones(head)
        for zone in zones:
            for k, st in self.zone_products(head, zone).items():
                if st.ok and self.baked_hash(head, k) == st.inputs_hash:
                    continue
                plan.products[k] = st
                plan.why[k] = "planned from the tree"
        baked = self.config.baked_dir
        for zone, tods in self.baked_folders(head).items():
            if zone not in zones:
                plan.removed.append(f"{baked}/{zone}")
                continue
            have = set(self.lighting_names(head, zone))
            plan.removed.extend(f"{baked}/{zone}/{t}" for t in tods if t not in have)
        plan.removed = sorted(set(plan.removed))
        return plan

    def current(self, commit: str, key: ProductKey) -> ProductState | None:
        """The product at ``commit`` (None: its zone or time of day does not exist there)."""
        if self.zone_tree(commit, key.zone) is None:
            return None
        return self.zone_products(commit, key.zone).get(key)

    def removal_still_valid(self, commit: str, folder: str) -> bool:
        """A baked folder is still to be removed if its zone / time of day is still absent."""
        parts = folder.split("/")
        if len(parts) < 2:
            return False
        zone = parts[1]
        if len(parts) == 2:
            return self.zone_tree(commit, zone) is None or not self.zone_products(commit, zone)
        tod = parts[2]
        if not NAME_RE.match(tod):
            return True
        return tod not in self.lighting_names(commit, zone) or not self.zone_products(commit, zone)
