"""Assembly: level slices of a zone -> the mip-packed textures the game loads (docs/texture-format.md).

    irradiance.exr   tiled half RGBA, mip level k = slice k (k < N), levels N.. down to 1x1 padded
    ao.exr           tiled half Y, mip-packed the same way
    height.exr       tiled float Y, one level (highest geometry per texel, -10000 = nothing above)

Every texture carries its own description as ``bakefarm:*`` header attributes (zone, bounds,
datum, the N level heights, product, components, samples, seed, baker version, content hashes of
every input); ``bakefarm:description`` holds all of it as one canonical JSON document, which is
what :mod:`bakefarm.sampler` reads.  Writing is deterministic: no time stamps, fixed order of
operations, so the same slices give the same bytes.

Library use (the farm calls this)::

    from bakefarm.texture import assemble
    result = assemble("out/harbour-noon", "out/harbour-noon")   # reads slices/, manifest.json
    result.textures["irradiance"]  # Path of irradiance.exr
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import OpenImageIO as oiio

from .estimators import AO_SETTINGS_KEY, IRRADIANCE_SETTINGS
from .slices import HEIGHT_NO_HIT, LevelImage, SliceError, read_slice_exr

__all__ = [
    "TextureError", "TEXTURE_SCHEMA", "TEXTURE_NAMES", "TEXTURE_CHANNELS", "SliceSet", "AssembleResult", "find_slices",
    "load_slices", "slice_set", "components_of", "texture_description", "pad_chain", "write_texture_exr", "assemble",
    "read_texture_levels", "read_description", "ktx2_tool_dir", "export_ktx2",
]

TEXTURE_SCHEMA = "bakefarm.texture/1"
TEXTURE_NAMES = {"irradiance": "irradiance.exr", "ao": "ao.exr", "height": "height.exr"}
#: channels of each texture (file order); irradiance A = free-space (valid) fraction of the texel
TEXTURE_CHANNELS: dict[str, tuple[str, ...]] = {
    "irradiance": ("R", "G", "B", "A"),
    "ao": ("Y",),
    "height": ("Y",),
}
TILE = 64  # EXR tile size (smaller levels are one partial tile)
_SLICE_RE = re.compile(r"^(irradiance|ao|height)_L(\d+)\.exr$")


class TextureError(Exception):
    """Slices that cannot be assembled, or a file that is not a bakefarm texture."""


# --------------------------------------------------------------------------- reading slices


@dataclass
class SliceSet:
    """The slices of one product: ``images[k]`` is level k, ``paths[k]`` its file."""

    product: str
    images: list[LevelImage]
    paths: list[Path]
    attrs: dict[str, Any]  # the header attributes shared by every level (bakefarm:* only)

    @property
    def num_levels(self) -> int:
        return len(self.images)


@dataclass
class AssembleResult:
    out_dir: Path
    textures: dict[str, Path] = field(default_factory=dict)
    previews: list[Path] = field(default_factory=list)
    ktx2: dict[str, Path] = field(default_factory=dict)
    manifest: Path | None = None
    descriptions: dict[str, dict] = field(default_factory=dict)


def find_slices(source: Path | str) -> tuple[Path, Path | None]:
    """``(slices_dir, manifest_path_or_None)`` for a bake folder or its ``slices`` folder."""
    src = Path(source)
    if not src.exists():
        raise TextureError(f"{src}: not found")
    if not src.is_dir():
        raise TextureError(f"{src}: is not a folder (expected a bake folder or its slices/ folder)")
    slices = src / "slices" if (src / "slices").is_dir() else src
    for cand in (slices / "manifest.json", slices.parent / "manifest.json"):
        if cand.is_file():
            return slices, cand
    return slices, None


_SHARED = ("bakefarm:zone", "bakefarm:levels", "bakefarm:resolution", "bakefarm:bounds",
           "bakefarm:samples", "bakefarm:seed", "bakefarm:baker_version", "bakefarm:tod",
           "bakefarm:min_valid_fraction")


def _show(p: Path, base: Path) -> str:
    try:
        return p.relative_to(base).as_posix()
    except ValueError:
        return str(p)


def load_slices(slices_dir: Path | str, products: Sequence[str] | None = None,
                zone: str | None = None) -> dict[str, SliceSet]:
    """Read and check every ``<product>_L<k>.exr`` in ``slices_dir``.

    Fails (TextureError naming the file) when a slice is of another zone than the others (or
    than ``zone``), a level is missing, a level has the wrong size, or the slices of a product
    disagree on heights, bounds, resolution, samples, seed, baker version or time of day.
    """
    sdir = Path(slices_dir)
    base = sdir.parent
    found: dict[str, dict[int, Path]] = {}
    for p in sorted(sdir.iterdir(), key=lambda p: p.name) if sdir.is_dir() else []:
        m = _SLICE_RE.match(p.name)
        if m and p.is_file():
            found.setdefault(m.group(1), {})[int(m.group(2))] = p
    if products is not None:
        found = {k: v for k, v in found.items() if k in products}
        for want in products:
            if want not in found:
                raise TextureError(f"{sdir}: no {want}_L<k>.exr slices")
    if not found:
        raise TextureError(f"{sdir}: no slices (<product>_L<k>.exr) to assemble")

    sets: dict[str, SliceSet] = {}
    first_zone: tuple[str, Path] | None = (zone, None) if zone else None
    for product in ("irradiance", "ao", "height"):
        if product not in found:
            continue
        images: dict[int, LevelImage] = {}
        shared: dict[str, Any] = {}
        shared_from: dict[str, Path] = {}
        for k, path in sorted(found[product].items()):
            shown = _show(path, base)
            try:
                img = read_slice_exr(path)
            except SliceError as e:
                raise TextureError(str(e)) from None
            a = img.attrs
            if a.get("bakefarm:product") != product:
                raise TextureError(f"{shown}: header bakefarm:product = {a.get('bakefarm:product')!r}, "
                                   f"the file name says {product!r}")
            if int(a.get("bakefarm:level", -1)) != k:
                raise TextureError(f"{shown}: header bakefarm:level = {a.get('bakefarm:level')!r}, "
                                   f"the file name says {k}")
            zname = a.get("bakefarm:zone")
            if zname is None:
                raise TextureError(f"{shown}: not a bakefarm slice (no bakefarm:zone header)")
            if first_zone is None:
                first_zone = (zname, path)
            elif zname != first_zone[0]:
                other = (f"the other slices ({_show(first_zone[1], base)}) are of zone {first_zone[0]!r}"
                         if first_zone[1] is not None else f"assembling zone {first_zone[0]!r}")
                raise TextureError(f"{shown}: slice of zone {zname!r}, but {other}")
            for key in _SHARED:
                if key not in a:
                    continue
                if key in shared and shared[key] != a[key]:
                    raise TextureError(f"{shown}: header {key} = {a[key]!r} differs from "
                                       f"{_show(shared_from[key], base)} ({shared[key]!r})")
                shared.setdefault(key, a[key])
                shared_from.setdefault(key, path)
            images[k] = img
        heights = shared.get("bakefarm:levels")
        res = shared.get("bakefarm:resolution")
        if heights is None or res is None:
            raise TextureError(f"{product}: slices lack bakefarm:levels / bakefarm:resolution headers")
        heights = [float(h) for h in (heights if isinstance(heights, list) else [heights])]
        n = 1 if product == "height" else len(heights)
        want = list(range(n))
        missing = [k for k in want if k not in images]
        if missing:
            have = ", ".join(f"L{k}" for k in sorted(images)) or "none"
            raise TextureError(
                f"{_show(sdir, base) if sdir != base else sdir}: {product} level"
                f"{'s' if len(missing) > 1 else ''} {', '.join(f'L{k}' for k in missing)} missing "
                f"({n} level{'s' if n > 1 else ''} expected from bakefarm:levels = {heights}; found {have})")
        extra = [k for k in images if k >= n]
        if extra:
            raise TextureError(f"{_show(found[product][extra[0]], base)}: level {extra[0]} beyond the "
                               f"{n} levels of bakefarm:levels = {heights}")
        for k in want:
            img = images[k]
            size = max(1, int(res) >> k)
            h, w = img.values.shape[:2]
            if (h, w) != (size, size):
                raise TextureError(f"{_show(found[product][k], base)}: is {w}x{h}, but level {k} of a "
                                   f"{res}x{res} texture must be {size}x{size}")
        attrs = dict(shared)
        attrs["bakefarm:levels"] = heights
        sets[product] = SliceSet(product, [images[k] for k in want], [found[product][k] for k in want], attrs)

    # products must describe the same zone layout
    ref = None
    for s in sets.values():
        key = (s.attrs.get("bakefarm:bounds"), s.attrs.get("bakefarm:resolution"))
        lv = s.attrs.get("bakefarm:levels")
        if ref is None:
            ref = (s, key, lv)
            continue
        if key != ref[1] or (s.product != "height" and ref[0].product != "height" and lv != ref[2]):
            raise TextureError(f"{_show(s.paths[0], base)}: {s.product} slices have bounds/resolution/levels "
                               f"{key + (lv,)} but {ref[0].product} slices have {ref[1] + (ref[2],)}")
    return sets


def _as_stored(a: np.ndarray, pixel_type) -> np.ndarray:
    """``a`` as a slice file stores and reads it back: float32, through half for HALF channels."""
    a = np.asarray(a, np.float32)
    if pixel_type == oiio.HALF:
        with np.errstate(over="ignore"):
            return a.astype(np.float16).astype(np.float32)
    return a


def slice_set(product: str, images: Sequence[LevelImage], attrs: Sequence[Mapping[str, Any]]) -> SliceSet:
    """The :class:`SliceSet` that :func:`load_slices` would read back from slices written with
    these images and header attributes (bakefarm.slices.write_slice_exr), made in memory: values
    and valid fractions rounded to the half floats the files hold (height values stay float), the
    attributes every level shares.  A bake that has just written its slices assembles from this
    instead of reading them again, with the same bytes."""
    if not images:
        raise TextureError(f"{product}: no levels to assemble")
    vtype = oiio.FLOAT if product == "height" else oiio.HALF
    stored = []
    for img in images:
        values = _as_stored(img.values, vtype).reshape(img.size, img.size, -1)
        stored.append(LevelImage(img.product, img.level, img.size, values, _as_stored(img.valid, oiio.HALF),
                                 img.stats, dict(img.attrs), img.filled, img.source_level))
    shared = {k: v for k, v in attrs[0].items() if k in _SHARED}
    shared["bakefarm:levels"] = [float(h) for h in shared.get("bakefarm:levels", [])]
    return SliceSet(product, stored, [], shared)


# --------------------------------------------------------------------------- description


def components_of(include_direct: bool) -> list[str]:
    """What the irradiance texture holds (DESIGN: everything but what the engine adds)."""
    comp = ["sky", "emission", "interreflection"]
    if include_direct:
        comp += ["direct_sun", "direct_local"]
    return comp


def texture_description(product: str, s: SliceSet, manifest: Mapping[str, Any] | None) -> dict[str, Any]:
    """The canonical description a texture carries (``bakefarm:description``)."""
    a = s.attrs
    m = dict(manifest or {})
    zone = a.get("bakefarm:zone")
    if m.get("zone") not in (None, zone):
        raise TextureError(f"manifest.json is of zone {m.get('zone')!r}, the slices of zone {zone!r}")
    if product == "irradiance" and m.get("tod") not in (None, a.get("bakefarm:tod")):
        raise TextureError(f"manifest.json is of time of day {m.get('tod')!r}, the irradiance slices "
                           f"of {a.get('bakefarm:tod')!r}")
    bounds_l = [float(x) for x in a["bakefarm:bounds"]]
    bounds = dict(m.get("bounds") or {})
    if not bounds:
        bounds = {"x0": bounds_l[0], "z0": bounds_l[1], "x1": bounds_l[2], "z1": bounds_l[3]}
    levels = [float(h) for h in (m.get("levels") or a["bakefarm:levels"])]
    if [float(np.float32(h)) for h in levels] != [float(np.float32(h)) for h in a["bakefarm:levels"]]:
        raise TextureError(f"manifest.json levels {levels} differ from the slices' {a['bakefarm:levels']}")
    settings = dict(m.get("settings") or {})
    resolution = int(a["bakefarm:resolution"])
    inputs = dict(m.get("inputs") or {})
    input_hash = dict(m.get("input_hash") or {})
    if product != "irradiance":  # geometry-only products do not depend on lighting
        inputs = {k: v for k, v in inputs.items() if not k.startswith(("lighting/", "sky/"))}
        input_hash = {k: v for k, v in input_hash.items() if k == "geometry"}
        settings = {k: v for k, v in settings.items() if k not in IRRADIANCE_SETTINGS}
    own = settings.pop(AO_SETTINGS_KEY, None) or {}  # AO's own estimator settings, at final
    settings.update(own if product == "ao" else {})
    d: dict[str, Any] = {
        "schema": TEXTURE_SCHEMA,
        "zone": zone,
        "product": product,
        "tod": a.get("bakefarm:tod") if product == "irradiance" else None,
        "bounds": {k: float(bounds[k]) for k in ("x0", "z0", "x1", "z1")},
        "datum": m.get("datum"),
        "resolution": resolution,
        "levels": levels if product != "height" else [],
        "num_levels": len(levels) if product != "height" else 1,
        "mip_levels": resolution.bit_length() if product != "height" else 1,
        "channels": list(TEXTURE_CHANNELS[product]),
        "units": {"irradiance": "W/m^2 (average directional irradiance A, linear RGB)",
                  "ao": "fraction of directions unoccluded within ao_radius",
                  "height": "metres, highest geometry per texel; -10000 = nothing above"}[product],
        "components": components_of(bool(settings.get("include_direct", False))) if product == "irradiance" else [],
        "samples": int(a["bakefarm:samples"]) if "bakefarm:samples" in a else m.get("samples"),
        "seed": str(a.get("bakefarm:seed", m.get("seed"))),
        "baker_version": a.get("bakefarm:baker_version", m.get("baker_version")),
        "quality": m.get("quality"),
        "settings": settings,
        "inputs": dict(sorted(inputs.items())),
        "input_hash": input_hash,
    }
    if product == "height":
        d["no_hit"] = HEIGHT_NO_HIT
    return d


def _attrs_from_description(d: Mapping[str, Any]) -> dict[str, Any]:
    b = d["bounds"]
    a: dict[str, Any] = {
        "bakefarm:schema": d["schema"],
        "bakefarm:zone": d["zone"],
        "bakefarm:product": d["product"],
        "bakefarm:bounds": [b["x0"], b["z0"], b["x1"], b["z1"]],
        "bakefarm:resolution": d["resolution"],
        "bakefarm:num_levels": d["num_levels"],
        "bakefarm:samples": d["samples"],
        "bakefarm:seed": d["seed"],
        "bakefarm:baker_version": d["baker_version"],
        "bakefarm:description": json.dumps(d, sort_keys=True, separators=(",", ":")),
    }
    if d["levels"]:
        a["bakefarm:levels"] = [float(h) for h in d["levels"]]
    if d.get("tod"):
        a["bakefarm:tod"] = d["tod"]
    if d.get("components"):
        a["bakefarm:components"] = ",".join(d["components"])
    if d.get("datum"):
        a["bakefarm:datum_crs"] = str(d["datum"].get("crs"))
        a["bakefarm:datum_origin"] = json.dumps(list(d["datum"].get("origin", [])))
    for k, v in sorted(d.get("input_hash", {}).items()):
        a[f"bakefarm:input_hash:{k}"] = v
    return a


# --------------------------------------------------------------------------- writing


def pad_chain(levels: Sequence[np.ndarray], resolution: int) -> list[np.ndarray]:
    """Levels 0..N-1 as given, then 2x2 box means of the last level down to 1x1 (float64 sums,
    cast to float32), so the file holds the full chain.  The padding is never sampled."""
    out = [np.asarray(v, np.float32) for v in levels]
    total = resolution.bit_length()
    while len(out) < total:
        v = out[-1].astype(np.float64)
        s = v.shape[0] // 2
        out.append(v.reshape((s, 2, s, 2) + v.shape[2:]).mean(axis=(1, 3)).astype(np.float32))
    return out


def _set_attr(spec: oiio.ImageSpec, name: str, value: Any) -> None:
    if value is None:
        return
    if isinstance(value, bool):
        spec.attribute(name, int(value))
    elif isinstance(value, int):
        spec.attribute(name, value)
    elif isinstance(value, float):
        spec.attribute(name, value)
    elif isinstance(value, str):
        spec.attribute(name, value)
    elif isinstance(value, (list, tuple)):
        spec.attribute(name, oiio.TypeDesc(f"float[{len(value)}]"), tuple(float(x) for x in value))
    else:
        spec.attribute(name, str(value))


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")


def write_texture_exr(path: Path | str, chain: Sequence[np.ndarray], channels: Sequence[str],
                      pixel_type, attrs: Mapping[str, Any]) -> Path:
    """Write a tiled OpenEXR with one mip level per entry of ``chain`` ((s, s, C) arrays, s
    halving down to 1, or a single level).  ZIP compression, clamp wrap, no time stamp."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    c = len(channels)
    tmp = _tmp(path)
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise TextureError(f"{path}: cannot create EXR writer: {oiio.geterror()}")
    if len(chain) > 1 and not out.supports("mipmap"):
        raise TextureError(f"{path}: the EXR writer does not support MIP maps")
    try:
        for k, level in enumerate(chain):
            data = np.ascontiguousarray(np.asarray(level, np.float32).reshape(level.shape[0], level.shape[1], c))
            h, w = data.shape[:2]
            spec = oiio.ImageSpec(w, h, c, pixel_type)
            spec.channelnames = tuple(channels)
            if c == 4:
                spec.alpha_channel = 3
            spec.tile_width = spec.tile_height = TILE
            spec.attribute("compression", "zip")
            spec.attribute("DateTime", "")
            if k == 0:
                spec.attribute("textureformat", "Plain Texture")
                spec.attribute("wrapmodes", "clamp,clamp")
                # MIPMAP_LEVELS (rounding down) or ONE_LEVEL: tiled EXRs default to a MIP map
                spec.attribute("openexr:levelmode", 1 if len(chain) > 1 else 0)
                spec.attribute("openexr:roundingmode", 0)
                for name, value in sorted(attrs.items()):
                    _set_attr(spec, name, value)
            mode = "Create" if k == 0 else "AppendMIPLevel"
            if not out.open(str(tmp), spec, mode):
                raise TextureError(f"{path}: cannot open level {k} for writing: {out.geterror()}")
            if not out.write_image(data):
                raise TextureError(f"{path}: writing level {k} failed: {out.geterror()}")
    finally:
        out.close()
    os.replace(tmp, path)
    return path


def _product_chain(product: str, s: SliceSet) -> list[np.ndarray]:
    if product == "irradiance":
        levels = [np.concatenate([img.values.reshape(img.size, img.size, 3),
                                  np.asarray(img.valid, np.float32)[:, :, None]], axis=2)
                  for img in s.images]
    else:
        levels = [img.values.reshape(img.size, img.size, 1) for img in s.images]
    if product == "height":
        return levels[:1]
    return pad_chain(levels, int(s.attrs["bakefarm:resolution"]))


def assemble(
    source: Path | str,
    out_dir: Path | str,
    *,
    products: Sequence[str] | None = None,
    manifest: Mapping[str, Any] | None = None,
    zone: str | None = None,
    previews: bool = True,
    ktx2: bool = False,
    write_manifest: bool = True,
    slices: Mapping[str, SliceSet] | None = None,
) -> AssembleResult:
    """Assemble the slices of a bake into irradiance.exr, ao.exr and height.exr in ``out_dir``.

    ``source`` is a bake folder (with ``slices/`` and ``manifest.json``) or a slices folder.
    ``manifest`` overrides the manifest found beside the slices (it supplies datum, settings
    and input hashes); ``zone`` makes slices of any other zone an error.  With ``previews``,
    ``out_dir/previews/`` gets a contact sheet per product and a vertical cross-section;
    with ``ktx2``, ``<product>.ktx2`` files are exported next to the EXRs.  With
    ``write_manifest``, ``out_dir/manifest.json`` is the source manifest plus a ``textures`` list.
    ``slices`` (:func:`slice_set` of each product) are the slices just written, taken from
    memory instead of read back from ``source`` (and the section samples the levels in memory).
    """
    if slices is not None:
        return _assemble_sets(dict(slices), Path(out_dir), manifest or {}, previews, ktx2, write_manifest)
    slices_dir, mpath = find_slices(source)
    if manifest is None and mpath is not None:
        try:
            manifest = json.loads(mpath.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise TextureError(f"{mpath}: cannot read: {e}") from None
    if manifest is None:
        raise TextureError(f"{slices_dir}: no manifest.json beside the slices (the textures must "
                           "carry the inputs' content hashes; pass a bake folder)")
    sets = load_slices(slices_dir, products, zone=zone or manifest.get("zone"))
    return _assemble_sets(sets, Path(out_dir), manifest, previews, ktx2, write_manifest, from_files=True)


def _write_textures(res: AssembleResult, chains: Mapping[str, list[np.ndarray]], ktx2: bool, out: Path) -> None:
    for product, chain in chains.items():
        ptype = oiio.FLOAT if product == "height" else oiio.HALF
        p = write_texture_exr(res.textures[product], chain, TEXTURE_CHANNELS[product], ptype,
                              _attrs_from_description(res.descriptions[product]))
        if ktx2 and product != "height":
            res.ktx2[product] = export_ktx2(p, out / f"{product}.ktx2")


def _assemble_sets(sets: dict[str, SliceSet], out: Path, manifest: Mapping[str, Any], previews: bool, ktx2: bool,
                   write_manifest: bool, *, from_files: bool = False) -> AssembleResult:
    out.mkdir(parents=True, exist_ok=True)
    res = AssembleResult(out)
    chains: dict[str, list[np.ndarray]] = {}
    for product, s in sets.items():
        res.descriptions[product] = texture_description(product, s, manifest)
        chains[product] = _product_chain(product, s)
        res.textures[product] = out / TEXTURE_NAMES[product]
    from concurrent.futures import ThreadPoolExecutor

    from .texpreview import write_texture_previews

    if previews and not from_files:  # drawn from the levels in memory while the EXRs are encoded (same bytes)
        with ThreadPoolExecutor(1, thread_name_prefix="bakefarm-previews") as pool:
            drawing = pool.submit(write_texture_previews, res, sets, out / "previews", chains)
            _write_textures(res, chains, ktx2, out)
        res.previews = drawing.result()
    else:
        _write_textures(res, chains, ktx2, out)
        if previews:  # the section samples the files just written
            res.previews = write_texture_previews(res, sets, out / "previews", None)
    if write_manifest:
        from .zones import sha256_file

        m = dict(manifest)
        m["textures"] = [
            {"product": prod, "path": _show(p, out), "sha256": sha256_file(p), "bytes": p.stat().st_size}
            for prod, p in list(res.textures.items()) + [(f"{k}.ktx2", v) for k, v in res.ktx2.items()]
        ]
        m["texture_previews"] = [{"path": _show(p, out), "sha256": sha256_file(p)} for p in res.previews]
        mp = out / "manifest.json"
        tmp = mp.with_name("manifest.json.tmp")
        tmp.write_text(json.dumps(m, indent=2) + "\n", encoding="utf-8")
        tmp.replace(mp)
        res.manifest = mp
    return res


# --------------------------------------------------------------------------- reading textures


def read_description(path: Path | str) -> dict[str, Any]:
    """The ``bakefarm:description`` of a texture; TextureError if it has none."""
    path = Path(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise TextureError(f"{path}: cannot open: {oiio.geterror().strip() or 'unknown error'}")
    try:
        return _description(inp.spec(), path)
    finally:
        inp.close()


def _description(spec, path: Path) -> dict[str, Any]:
    raw = spec.getattribute("bakefarm:description")
    if raw is None:
        raise TextureError(f"{path}: not a bakefarm texture: no bakefarm:description metadata "
                           "(zone bounds and level heights are needed to sample it; assemble it "
                           "with `bakefarm assemble`)")
    try:
        d = json.loads(raw)
    except ValueError as e:
        raise TextureError(f"{path}: bakefarm:description is not valid JSON: {e}") from None
    if not isinstance(d, dict) or d.get("schema") != TEXTURE_SCHEMA:
        raise TextureError(f"{path}: bakefarm:description schema {d.get('schema') if isinstance(d, dict) else d!r}, "
                           f"expected {TEXTURE_SCHEMA!r}")
    return d


def read_texture_levels(path: Path | str, levels: int | None = None,
                        pixel_format=oiio.FLOAT) -> tuple[list[np.ndarray], dict[str, Any], list[str]]:
    """``(levels (s, s, C) arrays, description, channel names)``; the first ``levels`` mip
    levels (default: every stored level)."""
    path = Path(path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise TextureError(f"{path}: cannot open: {oiio.geterror().strip() or 'unknown error'}")
    try:
        d = _description(inp.spec(), path)
        names = list(inp.spec().channelnames)
        out = []
        k = 0
        while inp.seek_subimage(0, k):
            if levels is not None and k >= levels:
                break
            spec = inp.spec()
            px = inp.read_image(0, k, 0, spec.nchannels, pixel_format)
            if px is None:
                raise TextureError(f"{path}: cannot read level {k}: {inp.geterror()}")
            out.append(np.asarray(px).reshape(spec.height, spec.width, spec.nchannels))
            k += 1
        return out, d, names
    finally:
        inp.close()


# --------------------------------------------------------------------------- KTX2 (bakefarm.texture_ktx2)


def ktx2_tool_dir() -> Path:
    from .texture_ktx2 import ktx2_tool_dir as tool_dir

    return tool_dir()


def export_ktx2(exr_path: Path | str, out_path: Path | str, *, node: str | None = None) -> Path:
    """The texture as KTX2 (:func:`bakefarm.texture_ktx2.export_ktx2`)."""
    from .texture_ktx2 import export_ktx2 as export

    return export(exr_path, out_path, node=node)
