"""The one Python reader of a zone's geometry files: glTF 2.0 / GLB (through pygltflib) and OBJ + MTL.

It reads what the worker reads (baker-worker/src/bake/gltf_reader.cpp, obj_reader.cpp), the same
way: the default scene's node tree with node transforms (a mirroring transform flips the winding,
so fronts stay counter-clockwise), or every mesh once untransformed when the file has no scene;
triangles, strips and fans (points and lines cast no shadow and are skipped); POSITION a float
VEC3 accessor, indices unsigned byte / short / int scalars inside the vertex count, accessors
inside their buffer view and buffer, a node tree at most 64 deep.  Per material: the mean albedo
(baseColorFactor, clamped to 0.999 like the baker) and emission (emissiveFactor times
KHR_materials_emissive_strength); textures are flagged, not sampled.

Users: :mod:`bakefarm.placement` (the height field behind ``levels = "auto"``) and the Mitsuba
reference (bakefarm_tools.reference.geometry).  A file that cannot be read raises
:class:`MeshReadError` (a ValueError) whose message starts with the file's path.
"""

from __future__ import annotations

import base64
import struct
import urllib.parse
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["ALBEDO_MAX", "MAX_NODE_DEPTH", "MeshReadError", "TriangleGroup", "read_geometry", "read_gltf",
           "read_obj"]

ALBEDO_MAX = 0.999  # the baker clamps albedo below 1 (energy must leave a bounce)
MAX_NODE_DEPTH = 64  # as the worker: deeper is a cycle or an attack
DEFAULT_ALBEDO = (0.5, 0.5, 0.5)  # a primitive without a material

_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_INDEX_COMPONENTS = (5121, 5123, 5125)
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_POINTS_AND_LINES = (0, 1, 2, 3)
_TRIANGLES, _STRIP, _FAN = 4, 5, 6


class MeshReadError(ValueError):
    """A geometry file that cannot be read: ``str()`` is ``"<path>: <detail>"``, the detail
    naming the element (``meshes[0].primitives[1].indices: ...``) or the line (``line 12: ...``)."""

    def __init__(self, path: Path | str, detail: str):
        self.path = str(path)
        self.detail = detail
        super().__init__(f"{path}: {detail}")

    def __reduce__(self):  # picklable despite the custom __init__
        return (MeshReadError, (self.path, self.detail))


@dataclass
class TriangleGroup:
    """Triangles of one material: ``triangles`` is (n, 3, 3) float64 world positions, fronts
    counter-clockwise; ``textured``: the material has a base colour or emissive texture."""

    name: str
    triangles: np.ndarray
    albedo: tuple[float, float, float]
    emission: tuple[float, float, float]
    textured: bool = False


def read_geometry(paths: Iterable[Path | str]) -> list[TriangleGroup]:
    """Every file's groups, in order (.glb / .gltf / .obj)."""
    groups: list[TriangleGroup] = []
    for p in paths:
        p = Path(p)
        ext = p.suffix.lower()
        if ext in (".glb", ".gltf"):
            groups += read_gltf(p)
        elif ext == ".obj":
            groups += read_obj(p)
        else:
            raise MeshReadError(p, f"unsupported geometry format {ext or '(no extension)'!r}")
    return groups


def read_gltf(path: Path | str) -> list[TriangleGroup]:
    """Triangles per material (albedo, emission), in the order the materials first appear."""
    path = Path(path)
    try:
        return _GltfReader(path).groups()
    except MeshReadError:
        raise
    except (ValueError, KeyError, IndexError, TypeError, AttributeError, OverflowError, RecursionError,
            MemoryError, struct.error, OSError) as e:  # what malformed content raises in pygltflib and numpy
        raise MeshReadError(path, f"malformed glTF ({type(e).__name__}: {e})") from None


class _GltfReader:
    def __init__(self, path: Path):
        import pygltflib

        self.path = path
        self.gltf = pygltflib.GLTF2().load(str(path))
        if self.gltf is None:
            raise MeshReadError(path, "not a glTF file")
        self.blob = self.gltf.binary_blob() if path.suffix.lower() == ".glb" else None
        self._buffers: dict[int, bytes] = {}
        self._by_material: dict[tuple, list[np.ndarray]] = {}
        self._material_of: dict[tuple, tuple[str, bool]] = {}

    def fail(self, where: str, why: str) -> MeshReadError:
        return MeshReadError(self.path, f"{where}: {why}")

    def groups(self) -> list[TriangleGroup]:
        g = self.gltf
        if not g.scenes:  # no scene: every mesh once, untransformed
            for m, mesh in enumerate(g.meshes):
                for p, prim in enumerate(mesh.primitives):
                    self.primitive(prim, np.eye(4), f"meshes[{m}].primitives[{p}]")
        else:
            scene = g.scene if g.scene is not None else 0
            if not 0 <= scene < len(g.scenes):
                raise self.fail("scene", "no such scene")
            for root in g.scenes[scene].nodes or []:
                self.node(root, np.eye(4), 0)
        return [TriangleGroup(self._material_of[k][0], np.concatenate(tris), k[0], k[1], self._material_of[k][1])
                for k, tris in self._by_material.items()]

    def node(self, index: int, parent: np.ndarray, depth: int) -> None:
        where = f"nodes[{index}]"
        if not 0 <= index < len(self.gltf.nodes):
            raise self.fail(where, "no such node")
        if depth > MAX_NODE_DEPTH:
            raise self.fail(where, f"node hierarchy deeper than {MAX_NODE_DEPTH} (a cycle?)")
        n = self.gltf.nodes[index]
        m = parent @ _node_matrix(n)
        if n.mesh is not None:
            if not 0 <= n.mesh < len(self.gltf.meshes):
                raise self.fail(f"{where}.mesh", "no such mesh")
            for p, prim in enumerate(self.gltf.meshes[n.mesh].primitives):
                self.primitive(prim, m, f"meshes[{n.mesh}].primitives[{p}]")
        for child in n.children or []:
            self.node(child, m, depth + 1)

    def primitive(self, prim, m: np.ndarray, where: str) -> None:
        mode = _TRIANGLES if prim.mode is None else prim.mode
        if mode in _POINTS_AND_LINES:
            return
        if mode not in (_TRIANGLES, _STRIP, _FAN):
            raise self.fail(f"{where}.mode", f"unknown primitive mode {mode}")
        pos_index = prim.attributes.POSITION
        if pos_index is None:
            raise self.fail(f"{where}.attributes.POSITION", "missing")
        pos_acc = self.accessor_of(pos_index, f"{where}.attributes.POSITION")
        if pos_acc.type != "VEC3" or pos_acc.componentType != 5126:
            raise self.fail(f"{where}.attributes.POSITION", "POSITION must be a float VEC3 accessor")
        pos = self.read(pos_index, f"{where}.attributes.POSITION").astype(np.float64)
        if prim.indices is not None:
            ia = self.accessor_of(prim.indices, f"{where}.indices")
            if ia.componentType not in _INDEX_COMPONENTS or ia.type != "SCALAR":
                raise self.fail(f"{where}.indices", "must be unsigned byte, short or int scalars")
            idx = self.read(prim.indices, f"{where}.indices").reshape(-1).astype(np.int64)
            if len(idx) and idx.max() >= len(pos):
                raise self.fail(f"{where}.indices", f"index {int(idx.max())} is past the {len(pos)} vertices")
        else:
            idx = np.arange(len(pos), dtype=np.int64)
        tris = _triangulate(idx, mode)
        if np.linalg.det(m[:3, :3]) < 0:  # a mirroring transform turns counter-clockwise into clockwise
            tris = tris[:, [0, 2, 1]]
        world = pos @ m[:3, :3].T + m[:3, 3]
        name, albedo, emission, textured = self.material(prim.material)
        key = (albedo, emission)
        self._by_material.setdefault(key, []).append(world[tris])
        self._material_of.setdefault(key, (name, textured))

    def material(self, index: int | None) -> tuple[str, tuple, tuple, bool]:
        if index is None:
            return "default", DEFAULT_ALBEDO, (0.0, 0.0, 0.0), False
        if not 0 <= index < len(self.gltf.materials):
            raise self.fail("materials", f"index {index} out of range")
        mat = self.gltf.materials[index]
        pbr = mat.pbrMetallicRoughness
        base = np.array((pbr.baseColorFactor if pbr and pbr.baseColorFactor else [1, 1, 1, 1])[:3], np.float64)
        emissive = np.array(mat.emissiveFactor or [0, 0, 0], np.float64)
        strength = ((mat.extensions or {}).get("KHR_materials_emissive_strength") or {}).get("emissiveStrength", 1.0)
        textured = bool((pbr and pbr.baseColorTexture is not None) or mat.emissiveTexture is not None)
        albedo = tuple(float(c) for c in np.minimum(base, ALBEDO_MAX))
        return mat.name or f"material{index}", albedo, tuple(float(c) for c in emissive * strength), textured

    def accessor_of(self, index: int, where: str):
        if not 0 <= index < len(self.gltf.accessors):
            raise self.fail(where, "accessor index out of range")
        return self.gltf.accessors[index]

    def read(self, index: int, where: str) -> np.ndarray:
        acc = self.accessor_of(index, where)
        dt = np.dtype(_COMPONENTS[acc.componentType])
        n = _NCOMP[acc.type]
        if acc.bufferView is None or not 0 <= acc.bufferView < len(self.gltf.bufferViews):
            raise self.fail(where, "accessor has no buffer view")
        view = self.gltf.bufferViews[acc.bufferView]
        buf = self.buffer(view.buffer, where)
        element = n * dt.itemsize
        stride = view.byteStride or element
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        end = start + (acc.count - 1) * stride + element if acc.count else start
        if end > (view.byteOffset or 0) + view.byteLength or end > len(buf):
            raise self.fail(where, "accessor reaches past the end of its buffer")
        raw = np.frombuffer(buf, np.uint8, end - start, start)
        rows = np.lib.stride_tricks.as_strided(raw, (acc.count, element), (stride, 1))
        return np.ascontiguousarray(rows).view(dt).reshape(acc.count, n)

    def buffer(self, index: int, where: str) -> bytes:
        if index not in self._buffers:
            if not 0 <= index < len(self.gltf.buffers):
                raise self.fail(where, "no such buffer")
            uri = self.gltf.buffers[index].uri
            if uri is None:
                data = self.blob or b""
            elif uri.startswith("data:"):
                data = base64.b64decode(uri.split(",", 1)[1])
            else:
                data = (self.path.parent / urllib.parse.unquote(uri)).read_bytes()
            self._buffers[index] = data
        return self._buffers[index]


def _triangulate(idx: np.ndarray, mode: int) -> np.ndarray:
    """(n, 3) vertex indices of the triangles of a primitive, in the worker's order."""
    if mode == _TRIANGLES:
        return idx[: len(idx) - len(idx) % 3].reshape(-1, 3)
    if len(idx) < 3:
        return np.zeros((0, 3), np.int64)
    i = np.arange(2, len(idx))
    if mode == _STRIP:  # every other triangle reversed, so all keep the strip's winding
        odd = i & 1
        return np.stack([idx[i - 2 + odd], idx[i - 1 - odd], idx[i]], axis=1)
    return np.stack([np.full(len(i), idx[0]), idx[i - 1], idx[i]], axis=1)  # fan


def _node_matrix(node) -> np.ndarray:
    """A node's local transform, T * R * S (or its matrix, column-major)."""
    if node.matrix:
        return np.asarray(node.matrix, np.float64).reshape(4, 4).T
    m = np.eye(4)
    if node.scale:
        m = np.diag([*node.scale, 1.0]) @ m
    if node.rotation:
        x, y, z, w = node.rotation
        r = np.eye(4)
        r[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
        m = r @ m
    if node.translation:
        t = np.eye(4)
        t[:3, 3] = node.translation
        m = t @ m
    return m


def read_obj(path: Path | str) -> list[TriangleGroup]:
    """OBJ with its MTL libraries (Kd, Ke); polygons fanned into triangles, one group per
    ``usemtl`` material.  A bad line raises MeshReadError naming the file and line."""
    path = Path(path)
    materials: dict[str, list] = {}
    verts: list[list[float]] = []
    faces: dict[str, list[tuple[int, int, int]]] = {}
    current = "__default__"
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise MeshReadError(path, f"cannot read: {e.strerror or e}") from None
    for lineno, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        try:
            if parts[0] == "mtllib":
                _read_mtl(path.parent / " ".join(parts[1:]), materials)
            elif parts[0] == "v":
                if len(parts) < 4:
                    raise ValueError("a vertex needs 3 coordinates")
                verts.append([float(x) for x in parts[1:4]])
            elif parts[0] == "usemtl" and len(parts) > 1:
                current = parts[1]
            elif parts[0] == "f":
                ids = []
                for tok in parts[1:]:
                    i = int(tok.split("/")[0])
                    v = i - 1 if i > 0 else len(verts) + i
                    if not 0 <= v < len(verts):
                        raise ValueError(f"vertex {i} does not exist ({len(verts)} so far)")
                    ids.append(v)
                for k in range(1, len(ids) - 1):
                    faces.setdefault(current, []).append((ids[0], ids[k], ids[k + 1]))
        except (ValueError, OSError) as e:
            raise MeshReadError(path, f"line {lineno}: {e}") from None
    v = np.array(verts, dtype=np.float64).reshape(-1, 3)
    out = []
    for name, tris in faces.items():
        albedo, emission = materials.get(name, [DEFAULT_ALBEDO, (0.0, 0.0, 0.0)])
        out.append(TriangleGroup(name, v[np.array(tris)], tuple(albedo), tuple(emission)))
    return out


def _read_mtl(mtl: Path, materials: dict[str, list]) -> None:
    name = None
    for line in mtl.read_text(encoding="utf-8", errors="replace").splitlines():
        mp = line.split()
        if not mp:
            continue
        if mp[0] == "newmtl" and len(mp) > 1:
            name = mp[1]
            materials[name] = [DEFAULT_ALBEDO, (0.0, 0.0, 0.0)]
        elif mp[0] == "Kd" and name:
            materials[name][0] = tuple(min(float(x), ALBEDO_MAX) for x in mp[1:4])
        elif mp[0] == "Ke" and name:
            materials[name][1] = tuple(float(x) for x in mp[1:4])
