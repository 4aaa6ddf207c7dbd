"""Closed triangle solids (MeshBuilder) and their GLB files; the JSON guard against cjio's patch."""

from __future__ import annotations

import contextlib
import json
import json.encoder
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .common import _GENERATOR, MATERIALS, Material

# =========================================================================== JSON guard

_MISSING = object()


@contextlib.contextmanager
def _pristine_json():
    """Run with the standard json encoder and restore whatever was there afterwards.

    cjio (0.10) patches the json module globally on import (``json.encoder.float`` is
    replaced by a class printing 6 fixed decimals and the C encoder is switched off).
    That would change the glTF JSON we write (accessor min/max) depending on import
    order; inside this context the encoder is the stock one, and anything done to it
    inside (such as importing cjio) is undone on exit.
    """
    enc = json.encoder
    saved_float = enc.__dict__.get("float", _MISSING)
    saved_c = enc.c_make_encoder
    try:
        import _json  # the C accelerator, if present

        stock_c = getattr(_json, "make_encoder", None)
    except ImportError:  # pragma: no cover
        stock_c = None
    if saved_float is not _MISSING:
        del enc.float
    enc.c_make_encoder = stock_c
    try:
        yield
    finally:
        enc.__dict__.pop("float", None)
        if saved_float is not _MISSING:
            enc.float = saved_float
        enc.c_make_encoder = saved_c


# =========================================================================== meshes


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(v))
    if n == 0.0:
        raise ValueError("zero-length normal")
    return v / n


def _earclip(p2: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangulate a simple counter-clockwise polygon (small n) by ear clipping."""
    idx = list(range(len(p2)))
    tris: list[tuple[int, int, int]] = []

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    while len(idx) > 3:
        m = len(idx)
        for k in range(m):
            i0, i1, i2 = idx[k - 1], idx[k], idx[(k + 1) % m]
            a, b, c = p2[i0], p2[i1], p2[i2]
            if cross(a, b, c) <= 1e-12:
                continue  # reflex or degenerate corner
            inside = False
            for j in idx:
                if j in (i0, i1, i2):
                    continue
                p = p2[j]
                if cross(a, b, p) >= 0 and cross(b, c, p) >= 0 and cross(c, a, p) >= 0:
                    inside = True
                    break
            if inside:
                continue
            tris.append((i0, i1, i2))
            idx.pop(k)
            break
        else:
            raise ValueError("ear clipping failed (polygon not simple?)")
    tris.append((idx[0], idx[1], idx[2]))
    return tris


class MeshBuilder:
    """Triangles of one material, flat-shaded (each planar face has its own vertices)."""

    def __init__(self) -> None:
        self.positions: list[Sequence[float]] = []
        self.normals: list[Sequence[float]] = []
        self.triangles: list[tuple[int, int, int]] = []

    def __len__(self) -> int:
        return len(self.triangles)

    def face(self, pts, normal) -> None:
        """Add a planar simple polygon whose front side faces ``normal``."""
        pts = np.asarray(pts, dtype=np.float64)
        n = _unit(normal)
        a = np.eye(3)[int(np.argmin(np.abs(n)))]
        u = _unit(np.cross(a, n))
        v = np.cross(n, u)  # u x v = n: counter-clockwise in (u, v) = front side towards n
        p2 = np.stack([pts @ u, pts @ v], axis=1)
        area2 = float(np.sum(p2[:, 0] * np.roll(p2[:, 1], -1) - np.roll(p2[:, 0], -1) * p2[:, 1]))
        if area2 < 0:
            pts, p2 = pts[::-1], p2[::-1]
        base = len(self.positions)
        self.positions.extend(pts.tolist())
        self.normals.extend([n.tolist()] * len(pts))
        for i, j, k in _earclip(p2):
            self.triangles.append((base + i, base + j, base + k))

    def extrude(self, loop, along) -> None:
        """Closed prism: planar polygon ``loop`` (3D points) swept along the vector ``along``."""
        loop = np.asarray(loop, dtype=np.float64)
        along = np.asarray(along, dtype=np.float64)
        axis = _unit(along)
        newell = np.sum(np.cross(loop, np.roll(loop, -1, axis=0)), axis=0)
        if float(newell @ axis) < 0:
            loop = loop[::-1]  # counter-clockwise about the sweep axis
        top = loop + along  # computed once: caps and sides share exact coordinates
        self.face(loop, -axis)
        self.face(top, axis)
        m = len(loop)
        for i in range(m):
            a, b = loop[i], loop[(i + 1) % m]
            self.face([a, b, top[(i + 1) % m], top[i]], np.cross(b - a, axis))

    def box(self, x0, x1, y0, y1, z0, z1) -> None:
        self.extrude([(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)], (0.0, y1 - y0, 0.0))

    def ring(self, outer, inner, y0, y1) -> None:
        """Closed rectangular ring (a building around a yard): rects are (x0, x1, z0, z1)."""
        def corners(r, y):
            x0, x1, z0, z1 = r
            return np.array([(x0, y, z0), (x0, y, z1), (x1, y, z1), (x1, y, z0)], dtype=np.float64)

        ob, ot = corners(outer, y0), corners(outer, y1)
        ib, it = corners(inner, y0), corners(inner, y1)
        up = np.array([0.0, 1.0, 0.0])
        cx = 0.5 * (outer[0] + outer[1])
        cz = 0.5 * (outer[2] + outer[3])
        centre = np.array([cx, 0.0, cz])
        for i in range(4):
            j = (i + 1) % 4
            self.face([ot[i], ot[j], it[j], it[i]], up)
            self.face([ob[i], ob[j], ib[j], ib[i]], -up)
            mid = 0.5 * (ob[i] + ob[j])
            out = (mid - centre) * np.array([1.0, 0.0, 1.0])
            self.face([ob[i], ob[j], ot[j], ot[i]], out)  # outer wall faces away from the centre
            mid = 0.5 * (ib[i] + ib[j])
            out = (centre - mid) * np.array([1.0, 0.0, 1.0])
            self.face([ib[i], ib[j], it[j], it[i]], out)  # yard wall faces the yard

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = np.asarray(self.positions, dtype=np.float32).reshape(-1, 3)
        n = np.asarray(self.normals, dtype=np.float32).reshape(-1, 3)
        t = np.asarray(self.triangles, dtype=np.uint32).reshape(-1, 3)
        return p, n, t


# =========================================================================== glTF output


def _glb_bytes(prims: Sequence[tuple[Material, np.ndarray, np.ndarray, np.ndarray]]) -> bytes:
    """One node + mesh per material; POSITION, NORMAL (float32) and uint32 indices."""
    import pygltflib as g

    blob = bytearray()
    views: list = []
    accessors: list = []
    materials: list = []
    meshes: list = []
    nodes: list = []
    emissive_used = False

    def add_view(data: bytes, target: int) -> int:
        while len(blob) % 4:
            blob.append(0)
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
        blob.extend(data)
        return len(views) - 1

    for mat, pos, nrm, tri in prims:
        pos = np.ascontiguousarray(pos, dtype="<f4")
        nrm = np.ascontiguousarray(nrm, dtype="<f4")
        idx = np.ascontiguousarray(tri, dtype="<u4").reshape(-1)
        if len(idx) == 0:
            continue
        a_pos = len(accessors)
        accessors.append(g.Accessor(
            bufferView=add_view(pos.tobytes(), g.ARRAY_BUFFER), componentType=g.FLOAT,
            count=len(pos), type=g.VEC3,
            min=[float(x) for x in pos.min(axis=0)], max=[float(x) for x in pos.max(axis=0)]))
        a_nrm = len(accessors)
        accessors.append(g.Accessor(
            bufferView=add_view(nrm.tobytes(), g.ARRAY_BUFFER), componentType=g.FLOAT,
            count=len(nrm), type=g.VEC3,
            min=[float(x) for x in nrm.min(axis=0)], max=[float(x) for x in nrm.max(axis=0)]))
        a_idx = len(accessors)
        accessors.append(g.Accessor(
            bufferView=add_view(idx.tobytes(), g.ELEMENT_ARRAY_BUFFER), componentType=g.UNSIGNED_INT,
            count=len(idx), type=g.SCALAR, min=[int(idx.min())], max=[int(idx.max())]))
        gm = g.Material(
            name=mat.name,
            pbrMetallicRoughness=g.PbrMetallicRoughness(
                baseColorFactor=[float(c) for c in mat.albedo] + [1.0],
                metallicFactor=0.0, roughnessFactor=1.0),
        )
        if mat.emissive is not None:
            gm.emissiveFactor = [float(c) for c in mat.emissive]
            gm.extensions = {"KHR_materials_emissive_strength": {"emissiveStrength": float(mat.strength)}}
            emissive_used = True
        materials.append(gm)
        meshes.append(g.Mesh(name=mat.name, primitives=[g.Primitive(
            attributes=g.Attributes(POSITION=a_pos, NORMAL=a_nrm), indices=a_idx,
            material=len(materials) - 1, mode=g.TRIANGLES)]))
        nodes.append(g.Node(name=mat.name, mesh=len(meshes) - 1))

    while len(blob) % 4:
        blob.append(0)
    gltf = g.GLTF2(
        asset=g.Asset(version="2.0", generator=_GENERATOR),
        scene=0,
        scenes=[g.Scene(nodes=list(range(len(nodes))))],
        nodes=nodes, meshes=meshes, materials=materials, accessors=accessors,
        bufferViews=views, buffers=[g.Buffer(byteLength=len(blob))],
    )
    if emissive_used:
        gltf.extensionsUsed = ["KHR_materials_emissive_strength"]
    gltf.set_binary_blob(bytes(blob))
    with _pristine_json():
        return b"".join(gltf.save_to_bytes())


def _write_glb(path: Path, builders: dict[str, MeshBuilder]) -> int:
    prims = []
    ntri = 0
    for name in sorted(builders):
        b = builders[name]
        if len(b) == 0:
            continue
        p, n, t = b.arrays()
        prims.append((MATERIALS[name], p, n, t))
        ntri += len(t)
    _write_bytes(path, _glb_bytes(prims))
    return ntri


def _write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
