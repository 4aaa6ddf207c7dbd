"""The geometry files a zone lists: paths kept inside the zone, a quick check of each glTF / GLB / OBJ
file and the files it references (buffers, images, material libraries)."""

from __future__ import annotations

import json
import re
import struct
import urllib.parse
from pathlib import Path
from typing import Any

from .fields import AssetError, _describe, _display, _Fields, _resolve_inside
from .hashing import sha256_file
from .limits import _GLB_CHUNK_JSON, _GLB_MAGIC, GEOMETRY_EXTENSIONS
from .model import GeometryFile

# --------------------------------------------------------------------------- geometry


def _check_gltf_json(doc: Any, err, gpath: Path, root: Path, shown_base: Path) -> list[Path]:
    """Check a glTF JSON document; return the external files it references."""
    if not isinstance(doc, dict):
        raise err("JSON", "the glTF JSON is not an object")
    asset = doc.get("asset")
    if not isinstance(asset, dict) or not isinstance(asset.get("version"), str):
        raise err("asset.version", "missing (not a glTF 2.0 document)")
    if not asset["version"].startswith("2."):
        raise err("asset.version", f"{asset['version']!r} is not glTF 2.x")
    deps: list[Path] = []
    for group in ("buffers", "images"):
        items = doc.get(group, [])
        if not isinstance(items, list):
            raise err(group, "expected an array")
        for i, item in enumerate(items):
            if not isinstance(item, dict):
                raise err(f"{group}[{i}]", "expected an object")
            uri = item.get("uri")
            if uri is None:
                continue
            if not isinstance(uri, str):
                raise err(f"{group}[{i}].uri", "expected a string")
            if uri.startswith("data:"):
                continue
            if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*://", uri):
                raise err(f"{group}[{i}].uri", f"{uri!r}: only relative file URIs are supported")
            rel = urllib.parse.unquote(uri)
            base_rel = gpath.parent.relative_to(root.resolve()).as_posix()
            joined = rel if base_rel in ("", ".") else f"{base_rel}/{rel}"
            dep = _resolve_inside(root, joined, lambda why, f=f"{group}[{i}].uri": err(f, why))
            if not dep.is_file():
                raise err(f"{group}[{i}].uri", f"{uri!r}: file not found")
            deps.append(dep)
    return deps


def _check_geometry_file(gpath: Path, root: Path, shown_base: Path) -> list[Path]:
    """Quick sanity check of one geometry file; returns referenced files."""
    shown = _display(gpath, shown_base)

    def err(fieldname, why):
        return AssetError(shown, fieldname, why)

    ext = gpath.suffix.lower()
    try:
        size = gpath.stat().st_size
        with open(gpath, "rb") as f:
            if ext == ".glb":
                head = f.read(20)
                if len(head) < 12 or head[:4] != _GLB_MAGIC:
                    raise err("header", "not a binary glTF file (missing 'glTF' magic)")
                version, length = struct.unpack_from("<II", head, 4)
                if version != 2:
                    raise err("header", f"binary glTF version {version}, expected 2")
                if length != size:
                    raise err("header", f"declares {length} bytes but the file has {size} (truncated?)")
                if len(head) < 20:
                    raise err("JSON chunk", "missing")
                clen, ctype = struct.unpack_from("<II", head, 12)
                if ctype != _GLB_CHUNK_JSON:
                    raise err("JSON chunk", "the first chunk is not JSON")
                if 20 + clen > size:
                    raise err("JSON chunk", f"length {clen} runs past the end of the file")
                raw = f.read(clen)
                try:
                    doc = json.loads(raw.decode("utf-8"))
                except (UnicodeDecodeError, json.JSONDecodeError) as e:
                    raise err("JSON chunk", f"does not parse: {e}") from None
                return _check_gltf_json(doc, err, gpath, root, shown_base)
            if ext == ".gltf":
                raw = f.read()
                try:
                    doc = json.loads(raw.decode("utf-8"))
                except (UnicodeDecodeError, json.JSONDecodeError) as e:
                    raise err("JSON", f"does not parse: {e}") from None
                return _check_gltf_json(doc, err, gpath, root, shown_base)
            # OBJ: find material libraries
            deps = []
            for lineno, line in enumerate(f, 1):
                if not line.startswith(b"mtllib"):
                    continue
                parts = line.split(None, 1)
                if parts[0] != b"mtllib" or len(parts) < 2:
                    continue
                try:
                    name = parts[1].decode("utf-8").strip()
                except UnicodeDecodeError:
                    raise err(f"mtllib (line {lineno})", "not valid UTF-8") from None
                base_rel = gpath.parent.relative_to(root.resolve()).as_posix()
                joined = name if base_rel in ("", ".") else f"{base_rel}/{name}"
                dep = _resolve_inside(root, joined, lambda why, n=lineno: err(f"mtllib (line {n})", why))
                if not dep.is_file():
                    raise err(f"mtllib (line {lineno})", f"{name!r}: file not found")
                deps.append(dep)
            return deps
    except OSError as e:
        raise err("file", f"cannot read: {e.strerror or e}") from None


def _zone_geometry(t: _Fields, root: Path, shown: str, base: Path) -> tuple[GeometryFile, ...]:
    entries: list[tuple[str, str]] = []  # (field name, relative path)
    if t.has("geometry"):
        raw = t.raw("geometry")
        if not isinstance(raw, list):
            raise t.error("geometry", f"expected an array of paths, got {_describe(raw)}")
        for i, rel in enumerate(raw):
            if not isinstance(rel, str):
                raise AssetError(shown, f"geometry[{i}]", f"expected a path string, got {_describe(rel)}")
            entries.append((f"geometry[{i}]", rel))
    else:
        t.raw("geometry", None)
        gdir = root / "geometry"
        if gdir.is_dir():
            for p in sorted(gdir.iterdir(), key=lambda p: p.name):
                if p.suffix.lower() in GEOMETRY_EXTENSIONS and p.is_file():
                    entries.append(("geometry", f"geometry/{p.name}"))

    out: list[GeometryFile] = []
    seen: dict[Path, str] = {}
    for fname, rel in entries:
        def err(why, fname=fname):
            return AssetError(shown, fname, why)

        full = _resolve_inside(root, rel, err)
        if full.suffix.lower() not in GEOMETRY_EXTENSIONS:
            raise err(f"{rel!r}: unsupported geometry type {full.suffix or '(no extension)'!r} "
                      f"(expected {', '.join(GEOMETRY_EXTENSIONS)})")
        if not full.exists():
            raise err(f"{rel!r}: file not found")
        if not full.is_file():
            raise err(f"{rel!r}: is not a file")
        if full in seen:
            raise err(f"{rel!r} is listed twice (also as {seen[full]})")
        seen[full] = fname
        deps = _check_geometry_file(full, root, base)
        out.append(GeometryFile(
            rel=full.relative_to(root.resolve()).as_posix(),
            path=full,
            sha256=sha256_file(full),
            deps=tuple(deps),
        ))
    return tuple(out)
