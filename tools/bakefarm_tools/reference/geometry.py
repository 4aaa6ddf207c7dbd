"""Read a zone's geometry files into triangles per material, independently of the C++ loader.

Only what the baker models: triangle positions (node transforms applied, winding flipped under a
mirroring transform), per-material mean albedo (baseColorFactor; textures are not sampled here and
raise unless ``ignore_textures``) and emission (emissiveFactor times KHR_materials_emissive_strength),
albedo clamped to 0.999 like the baker.
"""

from __future__ import annotations

import base64
import json
import struct
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["TriangleGroup", "load_geometry", "load_gltf", "load_obj"]

ALBEDO_MAX = 0.999


@dataclass
class TriangleGroup:
    """Triangles of one material: ``triangles`` is (n, 3, 3) float64, counter-clockwise fronts."""

    name: str
    triangles: np.ndarray
    albedo: tuple[float, float, float]
    emission: tuple[float, float, float]


_COMPONENT = {5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _read_glb(path: Path) -> tuple[dict, bytes]:
    data = path.read_bytes()
    if path.suffix.lower() == ".gltf":
        doc = json.loads(data)
        bufs = doc.get("buffers", [])
        if len(bufs) != 1 or "uri" not in bufs[0]:
            raise ValueError(f"{path}: only single-buffer .gltf files are supported")
        uri = bufs[0]["uri"]
        if uri.startswith("data:"):  # zones.py accepts embedded buffers: read them too
            return doc, base64.b64decode(uri.split(",", 1)[1])
        return doc, (path.parent / urllib.parse.unquote(uri)).read_bytes()
    magic, _version, _length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF":
        raise ValueError(f"{path}: not a GLB file")
    offset, doc, blob = 12, None, b""
    while offset < len(data):
        length, kind = struct.unpack_from("<II", data, offset)
        chunk = data[offset + 8: offset + 8 + length]
        if kind == 0x4E4F534A:
            doc = json.loads(chunk)
        elif kind == 0x004E4942:
            blob = chunk
        offset += 8 + length
    return doc, blob


def _accessor(doc: dict, blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = np.dtype(_COMPONENT[acc["componentType"]])
    n = _NCOMP[acc["type"]]
    stride = view.get("byteStride") or dtype.itemsize * n
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    count = acc["count"]
    raw = np.frombuffer(blob, dtype=np.uint8, count=(count - 1) * stride + dtype.itemsize * n if count else 0,
                        offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(count, dtype.itemsize * n), strides=(stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(count, n)


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
    m = np.eye(4)
    if "scale" in node:
        m = np.diag([*node["scale"], 1.0]) @ m
    if "rotation" in node:
        x, y, z, w = node["rotation"]
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        rm = np.eye(4)
        rm[:3, :3] = r
        m = rm @ m
    if "translation" in node:
        t = np.eye(4)
        t[:3, 3] = node["translation"]
        m = t @ m
    return m


def _material(doc: dict, index: int | None, ignore_textures: bool, where: str):
    if index is None:
        return (0.5, 0.5, 0.5), (0.0, 0.0, 0.0), "default"
    mat = doc["materials"][index]
    pbr = mat.get("pbrMetallicRoughness", {})
    if ("baseColorTexture" in pbr or "emissiveTexture" in mat) and not ignore_textures:
        raise NotImplementedError(f"{where}: material {index} has textures (the reference reads factors only)")
    base = np.array(pbr.get("baseColorFactor", [1, 1, 1, 1])[:3], dtype=np.float64)
    emissive = np.array(mat.get("emissiveFactor", [0, 0, 0]), dtype=np.float64)
    strength = mat.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
    albedo = tuple(float(c) for c in np.minimum(base, ALBEDO_MAX))
    return albedo, tuple(float(c) for c in emissive * strength), mat.get("name", f"material{index}")


def load_gltf(path: Path | str, ignore_textures: bool = False) -> list[TriangleGroup]:
    """Triangles per material; a malformed file raises ValueError naming it."""
    path = Path(path)
    try:
        return _load_gltf(path, ignore_textures)
    except NotImplementedError:
        raise
    except (ValueError, KeyError, IndexError, TypeError, AttributeError, OverflowError, RecursionError,
            struct.error, OSError) as e:
        if str(e).startswith(f"{path}:"):
            raise
        raise ValueError(f"{path}: malformed glTF ({type(e).__name__}: {e})") from None


def _load_gltf(path: Path, ignore_textures: bool) -> list[TriangleGroup]:
    doc, blob = _read_glb(path)
    groups: dict[tuple, list[np.ndarray]] = {}
    names: dict[tuple, str] = {}

    def primitive(prim: dict, m: np.ndarray, where: str) -> None:
        mode = prim.get("mode", 4)
        if mode in (0, 1, 2, 3):
            return
        if mode != 4:
            raise NotImplementedError(f"{where}: primitive mode {mode}")
        pos = _accessor(doc, blob, prim["attributes"]["POSITION"]).astype(np.float64)
        idx = (_accessor(doc, blob, prim["indices"]).reshape(-1).astype(np.int64)
               if "indices" in prim else np.arange(len(pos)))
        idx = idx[: len(idx) - len(idx) % 3].reshape(-1, 3)
        world = pos @ m[:3, :3].T + m[:3, 3]
        if np.linalg.det(m[:3, :3]) < 0:
            idx = idx[:, [0, 2, 1]]
        albedo, emission, name = _material(doc, prim.get("material"), ignore_textures, where)
        key = (albedo, emission)
        groups.setdefault(key, []).append(world[idx])
        names.setdefault(key, name)

    def node(i: int, parent: np.ndarray) -> None:
        n = doc["nodes"][i]
        m = parent @ _node_matrix(n)
        if "mesh" in n:
            for p, prim in enumerate(doc["meshes"][n["mesh"]]["primitives"]):
                primitive(prim, m, f"{path}: meshes[{n['mesh']}].primitives[{p}]")
        for c in n.get("children", []):
            node(c, m)

    scenes = doc.get("scenes")
    if scenes:
        for root in scenes[doc.get("scene", 0)].get("nodes", []):
            node(root, np.eye(4))
    else:
        for mi, mesh in enumerate(doc.get("meshes", [])):
            for p, prim in enumerate(mesh["primitives"]):
                primitive(prim, np.eye(4), f"{path}: meshes[{mi}].primitives[{p}]")
    return [TriangleGroup(names[k], np.concatenate(v), k[0], k[1]) for k, v in groups.items()]


def load_obj(path: Path | str) -> list[TriangleGroup]:
    """OBJ with an MTL library (Kd, Ke); polygons fanned into triangles."""
    path = Path(path)
    materials: dict[str, tuple] = {}
    verts: list[list[float]] = []
    faces: dict[str, list] = {}
    current = "__default__"
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if parts[0] == "mtllib":
            mtl, name = path.parent / " ".join(parts[1:]), None
            for ml in mtl.read_text().splitlines():
                mp = ml.split()
                if not mp:
                    continue
                if mp[0] == "newmtl":
                    name = mp[1]
                    materials[name] = [(0.5, 0.5, 0.5), (0.0, 0.0, 0.0)]
                elif mp[0] == "Kd" and name:
                    materials[name][0] = tuple(min(float(x), ALBEDO_MAX) for x in mp[1:4])
                elif mp[0] == "Ke" and name:
                    materials[name][1] = tuple(float(x) for x in mp[1:4])
        elif parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "usemtl":
            current = parts[1]
        elif parts[0] == "f":
            ids = []
            for tok in parts[1:]:
                i = int(tok.split("/")[0])
                ids.append(i - 1 if i > 0 else len(verts) + i)
            for k in range(1, len(ids) - 1):
                faces.setdefault(current, []).append((ids[0], ids[k], ids[k + 1]))
    v = np.array(verts, dtype=np.float64)
    out = []
    for name, tris in faces.items():
        albedo, emission = materials.get(name, [(0.5, 0.5, 0.5), (0.0, 0.0, 0.0)])
        out.append(TriangleGroup(name, v[np.array(tris)], tuple(albedo), tuple(emission)))
    return out


def load_geometry(paths, ignore_textures: bool = False) -> list[TriangleGroup]:
    groups: list[TriangleGroup] = []
    for p in paths:
        p = Path(p)
        if p.suffix.lower() in (".glb", ".gltf"):
            groups += load_gltf(p, ignore_textures)
        elif p.suffix.lower() == ".obj":
            groups += load_obj(p)
        else:
            raise ValueError(f"{p}: unsupported geometry format")
    # Zero-area triangles have no normal (the baker drops them too).
    for g in groups:
        t = g.triangles
        area2 = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
        g.triangles = t[area2 > 1e-12]
    return [g for g in groups if len(g.triangles)]
