"""Example asset repository: procedural city zones plus a real district of Delft.

``create_examples(dest)`` writes, in the format of docs/asset-format.md::

    dest/zones/<zone>/zone.toml
    dest/zones/<zone>/geometry/{ground,buildings,signs}.glb   (procedural zones)
    dest/zones/<zone>/geometry/{ground,buildings,terrain}.glb (delft)
    dest/zones/<zone>/lighting/{dawn,noon,night}.toml

Procedural zones ("harbour", "oldtown", "downtown") are fully determined by their seed:
the same call writes byte-identical files.  Every solid (building, tier, bridge deck,
pillar, sign, container, ...) is a closed, outward-facing triangle mesh (counter-clockwise
front faces seen from outside, per-face normals), because the baker treats a ray whose
first hit is a back face as starting inside solid geometry.  Separate solids may touch
(coplanar contact faces) but never share an edge, so in every primitive each edge (by
position) is shared by exactly two triangles.  Solids reach 1 m below the ground plane
so that their bottoms are hidden under it.  The ground is a single-sided, up-facing,
hole-free grid of quads (one material per street / block / water cell) that covers the
zone bounds plus a margin.

The "delft" zone is the 3D BGT district shipped with cjio (CityJSON, EPSG:7415), loaded
and triangulated with cjio's API and turned into local y-up metres:
x = easting - ox, y = height - oh, z = -(northing - oy) (a rotation, so winding is kept).
LOD1 buildings (open at the bottom in the source) get floors and are closed solids; the
other objects form a 2.5D terrain sheet whose open edges get vertical skirts down to a
ground plane, so no ray from open air can reach the underside of the sheet.

The modules: common (constants, materials), meshes (closed solids, GLB output), tomlfiles
(zone.toml, lighting), city (the procedural city), procedural (the three procedural zones),
delft (the Delft zone); this one writes them all.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from .common import DEFAULT_DELFT_SOURCE, LEVELS
from .delft import _make_delft
from .procedural import _COMMON, PROCEDURAL_ZONES

__all__ = [
    "create_examples",
    "example_stats",
    "PROCEDURAL_ZONES",
    "LEVELS",
    "DEFAULT_DELFT_SOURCE",
]


def _build_all(dest: Path, delft_source: Path | None) -> dict[str, dict]:
    dest = Path(dest)
    out: dict[str, dict] = {}
    for name, (gen, desc) in PROCEDURAL_ZONES.items():
        out[name] = gen().write(dest / "zones" / name, f"{desc}\n{_COMMON}")
    if delft_source is None:
        delft_source = Path(os.environ.get("BAKEFARM_DELFT_SOURCE", DEFAULT_DELFT_SOURCE))
    delft_source = Path(delft_source)
    if not delft_source.is_file():
        warnings.warn(f"Delft source {delft_source} not found: skipping zone 'delft'", stacklevel=3)
        return out
    try:
        import cjio  # noqa: F401
    except ImportError:
        warnings.warn("cjio is not installed (pip install 'bakefarm[delft]'): skipping zone 'delft'",
                      stacklevel=3)
        return out
    out["delft"] = _make_delft(dest, delft_source)
    return out


def create_examples(dest: Path, delft_source: Path | None = None) -> list[str]:
    """Write the example asset repository under ``dest``; returns the zone names written.

    ``delft_source`` is the Delft CityJSON file (default: $BAKEFARM_DELFT_SOURCE or
    DEFAULT_DELFT_SOURCE).  If it is missing, or cjio is not installed, the "delft" zone is
    skipped with a warning.  Existing files of these zones are overwritten; nothing else
    under ``dest`` is touched (zone.toml lists its geometry files explicitly, so stale
    files in geometry/ are not picked up).
    """
    return list(_build_all(dest, delft_source))


def example_stats(dest: Path, delft_source: Path | None = None) -> dict[str, dict]:
    """Like create_examples, but returns per-zone statistics (triangle counts, bounds, features)."""
    return _build_all(dest, delft_source)
