"""Region bakes, output: the composited levels -> the texture, its previews and manifest.json,
written as a whole-zone bake writes them (bakefarm.bake.write_outputs, bakefarm.texture) plus a
``preview`` block (base commit, region, quality, base texture, the footprint per level) in the
manifest and in the texture's ``bakefarm:description``.

The texture's description is :func:`bakefarm.texture.texture_description` of the same slice
attributes and manifest fields a whole-zone bake of the same inputs has, so without its
``preview`` block it is that bake's description (tests/farm/test_region_bake.py compares them).
Levels N.. of the MIP chain are the base texture's own padding levels: they are never sampled
(docs/texture-format.md), and keeping them keeps every byte outside the footprints the
checked-in texture's.  No slices: outside its supports the farm knows only the checked-in
texture, which has no sample statistics.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import OpenImageIO as oiio

from ..bake import manifest_fields
from ..texture import TEXTURE_CHANNELS, TEXTURE_NAMES, SliceSet, texture_description, write_texture_exr
from ..texture import _attrs_from_description as texture_attributes
from ..zones import Lighting, Zone, sha256_file

__all__ = ["bake_manifest", "write_region_outputs"]


def bake_manifest(zone: Zone, lighting: Lighting | None, product: str, quality: str, samples: int,
                  baker_version: str | None) -> dict[str, Any]:
    """The manifest fields a whole-zone bake of one product writes (bakefarm.bake.write_outputs;
    a region bake's description must equal that bake's, so these are the same fields)."""
    return manifest_fields(zone, lighting, (product,), quality, samples, baker_version,
                           zone.bake.min_valid_fraction)


def _slice_attrs(zone: Zone, product: str, samples: int, baker_version: str | None, tod: str | None) -> dict:
    """The attributes every slice of a whole-zone bake shares (bakefarm.slices.slice_attributes,
    as bakefarm.texture.load_slices reads them back)."""
    b = zone.bounds
    a: dict[str, Any] = {"bakefarm:zone": zone.name, "bakefarm:levels": [float(h) for h in zone.levels],
                         "bakefarm:resolution": zone.resolution, "bakefarm:bounds": [b.x0, b.z0, b.x1, b.z1],
                         "bakefarm:samples": int(samples), "bakefarm:seed": str(zone.bake.seed),
                         "bakefarm:baker_version": str(baker_version if baker_version is not None else "unknown")}
    if tod is not None and product == "irradiance":
        a["bakefarm:tod"] = tod
    if product != "height":
        a["bakefarm:min_valid_fraction"] = float(zone.bake.min_valid_fraction)
    return a


def write_region_outputs(zone: Zone, lighting: Lighting | None, product: str, quality: str, samples: int,
                         baker_version: str | None, levels: Sequence[np.ndarray], padding: Sequence[np.ndarray],
                         preview: dict, out: Path) -> list[Path]:
    """Write ``<product>.exr`` (``levels`` k < N then the base's ``padding`` levels),
    ``previews/<product>_contact.png`` and ``_section.png`` and ``manifest.json`` into ``out``."""
    from ..texpreview import contact_sheet, cross_section

    out.mkdir(parents=True, exist_ok=True)
    manifest = bake_manifest(zone, lighting, product, quality, samples, baker_version)
    tod = manifest["tod"]
    sset = SliceSet(product, [], [], _slice_attrs(zone, product, samples, baker_version, tod))
    desc = texture_description(product, sset, manifest)
    desc["preview"] = preview
    chain = list(levels[:1]) if product == "height" else list(levels) + list(padding)
    ptype = oiio.FLOAT if product == "height" else oiio.HALF
    tex = write_texture_exr(out / TEXTURE_NAMES[product], chain, TEXTURE_CHANNELS[product], ptype,
                            texture_attributes(desc))
    written = [tex]
    valid = [np.asarray(lv[..., 3], np.float32) for lv in levels] if product == "irradiance" else None
    written.append(contact_sheet(product, list(levels), valid, desc, out / "previews" / f"{product}_contact.png",
                                 float(zone.bake.min_valid_fraction)))
    if product != "height":
        written.append(cross_section(tex, out / "previews" / f"{product}_section.png"))
    manifest["preview"] = preview
    manifest["outputs"] = [{"path": p.relative_to(out).as_posix(), "sha256": sha256_file(p)} for p in written]
    mp = out / "manifest.json"
    tmp = mp.with_name("manifest.json.tmp")
    tmp.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    tmp.replace(mp)
    return written + [mp]
