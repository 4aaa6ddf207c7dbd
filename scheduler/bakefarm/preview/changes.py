"""What changed: the products whose inputs in the working copy differ from the check-in at HEAD.

A product's **inputs hash** is the farm's one inputs key (:mod:`bakefarm.farm.inputs`); the
check-in records it in ``baked/<zone>[/<tod>]/manifest.json`` (docs/vcs.md).  The working copy's
hash is taken with the parameters the check-in was keyed with (its quality, baker version and
samples, read from the manifest's ``inputs`` document), so an untouched zone compares equal and
an edit compares different exactly when the farm would re-bake it.

Zones looked at: those with an edit in the working copy (tracked changes, staged or not, and
untracked files under ``zones/``: ``git status``), those whose folder at HEAD differs from the
commit the check-in was baked from (a local commit not yet pushed, or one the farm has not baked
yet), and every zone named with ``--zone``.  Each is validated as ``bakefarm validate`` does
(zone.toml, geometry, every lighting file) before anything is uploaded: an invalid file raises
:class:`bakefarm.zones.AssetError`, whose message is the validate command's error line.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..cli_errors import UsageError
from ..farm.inputs import default_baker_version, inputs_hash, product_inputs
from ..vcs.changes import ProductKey
from ..zones import Lighting, Zone, list_times_of_day, load_lighting, load_zone
from .workcopy import WorkCopy

__all__ = ["Change", "ZoneChanges", "Plan", "find_changes", "checked_in_entry", "PRODUCTS"]

PRODUCTS = ("irradiance", "ao", "height")


@dataclass
class Change:
    """One product of a zone: its hash in the working copy against the check-in's."""

    key: ProductKey
    working_hash: str
    checked_in_hash: str | None  # None: never checked in
    source_commit: str | None  # the commit the check-in was baked from

    @property
    def changed(self) -> bool:
        return self.working_hash != self.checked_in_hash

    @property
    def why(self) -> str:
        if self.checked_in_hash is None:
            return "never checked in"
        src = f" baked from {self.source_commit[:12]}" if self.source_commit else ""
        return f"its inputs differ from the check-in{src}"


@dataclass
class ZoneChanges:
    name: str
    zone: Zone
    lightings: dict[str, Lighting]
    changes: dict[ProductKey, Change]
    selected: list[ProductKey] = field(default_factory=list)

    def lighting(self, key: ProductKey) -> Lighting | None:
        return self.lightings[key.tod] if key.product == "irradiance" and key.tod else None


@dataclass
class Plan:
    head: str
    zones: list[ZoneChanges]
    looked_at: list[str]  # zone names compared

    @property
    def selected(self) -> list[tuple[ZoneChanges, ProductKey]]:
        return [(z, k) for z in self.zones for k in z.selected]


def checked_in_entry(manifests: dict[str, bytes | None], key: ProductKey, baked_dir: str) -> dict | None:
    """The manifest entry of ``key`` among manifests read from a tree ({path: bytes})."""
    data = manifests.get(key.manifest_path(baked_dir))
    if not data:
        return None
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return None
    entry = (doc.get("products") or {}).get(key.product) if isinstance(doc, dict) else None
    return entry if isinstance(entry, dict) else None


def _keyed_with(entry: dict | None, head_zone_toml: bytes | None) -> tuple[str, int | None, str]:
    """(quality, samples override or None, baker version) a check-in was keyed with."""
    inputs = (entry or {}).get("inputs") or {}
    quality = inputs.get("quality") if inputs.get("quality") in ("preview", "final") else "final"
    baker = inputs.get("baker_version") or default_baker_version()
    n = (inputs.get("settings") or {}).get("samples")
    samples = None
    if isinstance(n, int) and head_zone_toml is not None:
        # the farm keys with the zone's samples unless it runs with an override (VcsConfig.samples):
        # a recorded count other than the zone.toml's at HEAD is that override
        try:
            doc = tomllib.loads(head_zone_toml.decode("utf-8"))
            default = dict(Zone.__dataclass_fields__["quality"].default)[quality]
            configured = ((doc.get("quality") or {}).get(quality) or {}).get("samples", default)
        except (UnicodeDecodeError, tomllib.TOMLDecodeError, AttributeError, KeyError):
            configured = None
        if configured is not None and configured != n:
            samples = n
    return quality, samples, baker


def _zone_names(wc: WorkCopy) -> list[str]:
    zones = wc.root / wc.zones_dir
    return sorted(p.name for p in zones.iterdir() if p.is_dir() and (p / "zone.toml").is_file())


def _tod_names(zone_dir: Path) -> list[str]:
    return sorted(p.stem for p in (zone_dir / "lighting").glob("*.toml")) if (zone_dir / "lighting").is_dir() else []


def _keys(name: str, tods: Sequence[str]) -> list[ProductKey]:
    return [ProductKey(name, t, "irradiance") for t in tods] + [ProductKey(name, None, "ao"),
                                                                  ProductKey(name, None, "height")]


def find_changes(wc: WorkCopy, *, zones: Sequence[str] = (), tods: Sequence[str] = (), all_tods: bool = False,
                 products: Sequence[str] = PRODUCTS) -> Plan:
    """The plan of one preview: every compared zone's products and the selected ones (see the
    module docstring; ``tods`` narrows the irradiance products to those times of day,
    ``all_tods`` widens them to every time of day of a zone with a change)."""
    head = wc.head()
    if head is None:
        raise UsageError(f"preview: {wc.root} has no commit yet: there is no check-in to compare with")
    existing = _zone_names(wc)
    for z in zones:
        if z not in existing:
            raise UsageError(f"preview: --zone {z}: no {wc.zones_dir}/{z}/zone.toml in {wc.root} "
                             f"(zones: {', '.join(existing) or 'none'})")
    tods_of = {z: _tod_names(wc.root / wc.zones_dir / z) for z in existing}
    manifests = wc.read(head, [k.manifest_path(wc.baked_dir) for z in existing for k in _keys(z, tods_of[z])])
    if zones:
        candidates = list(dict.fromkeys(zones))
    else:
        edited = wc.edited_zones()
        # a zone whose folder at HEAD is not the one its check-in was baked from differs too
        sources: dict[str, set[str]] = {}
        for z in existing:
            for k in _keys(z, tods_of[z]):
                src = (checked_in_entry(manifests, k, wc.baked_dir) or {}).get("source_commit")
                sources.setdefault(z, set()).add(src if isinstance(src, str) else "")
        specs = [f"{head}:{wc.zones_dir}/{z}" for z in existing]
        specs += [f"{s}:{wc.zones_dir}/{z}" for z in existing for s in sources[z] if s]
        trees = wc.object_ids(specs)
        moved = {z for z in existing
                 if any(not s or trees.get(f"{s}:{wc.zones_dir}/{z}") != trees.get(f"{head}:{wc.zones_dir}/{z}")
                        for s in sources[z])}
        candidates = [z for z in existing if z in edited or z in moved]
    head_tomls = wc.read(head, [f"{wc.zones_dir}/{z}/zone.toml" for z in candidates])
    out = []
    for name in candidates:
        zone = load_zone(wc.root / wc.zones_dir / name)  # AssetError: the validate command's line
        names = list_times_of_day(zone)
        lightings = {t: load_lighting(zone, t) for t in names}
        for t in tods:
            if t not in lightings and zones:
                raise UsageError(f"preview: --tod {t}: {wc.zones_dir}/{name} has no lighting/{t}.toml "
                                 f"(times of day: {', '.join(names) or 'none'})")
        changes: dict[ProductKey, Change] = {}
        for key in _keys(name, names):
            entry = checked_in_entry(manifests, key, wc.baked_dir)
            quality, samples, baker = _keyed_with(entry, head_tomls.get(f"{wc.zones_dir}/{name}/zone.toml"))
            doc = product_inputs(zone, lightings.get(key.tod) if key.tod else None, key.product, quality=quality,
                                 samples=samples, baker=baker)
            h = (entry or {}).get("inputs_hash")
            changes[key] = Change(key, inputs_hash(doc), h if isinstance(h, str) else None,
                                  (entry or {}).get("source_commit"))
        zc = ZoneChanges(name, zone, lightings, changes)
        any_change = any(c.changed for c in changes.values())
        for key, c in changes.items():
            if key.product not in products:
                continue
            if key.product == "irradiance":
                if tods and key.tod not in tods:
                    continue
                if c.changed or (all_tods and any_change):
                    zc.selected.append(key)
            elif c.changed:
                zc.selected.append(key)
        out.append(zc)
    if tods and not zones:
        known = {t for z in out for t in z.lightings}
        unknown = [t for t in tods if t not in known and all(t not in tods_of[z] for z in existing)]
        if unknown:
            raise UsageError(f"preview: --tod {unknown[0]}: no zone has lighting/{unknown[0]}.toml")
    return Plan(head, out, candidates)
