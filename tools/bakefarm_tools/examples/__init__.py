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
"""

from __future__ import annotations

import contextlib
import json
import json.encoder
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

__all__ = [
    "create_examples",
    "PROCEDURAL_ZONES",
    "LEVELS",
    "DEFAULT_DELFT_SOURCE",
]

LEVELS = [1, 3, 6, 10, 16, 25, 40, 70, 120]
RESOLUTION = 512
PREVIEW_SAMPLES = 16
FINAL_SAMPLES = 256
TIMES_OF_DAY = ("dawn", "noon", "night")

#: Where the Delft CityJSON lives when no source is given (override: $BAKEFARM_DELFT_SOURCE):
#: the shared scenes folder beside the repository (<repo>/../shared).
DEFAULT_DELFT_SOURCE = Path(__file__).resolve().parents[4] / "shared" / "scenes" / "delft" / "delft.json"

_GENERATOR = "bakefarm.examples"
_Q = 0.125  # layout grid (exactly representable in float32)
_GROUND_MARGIN = 64.0  # metres of ground plane beyond the zone bounds
_BURY = -1.0  # solids start this far below the ground plane


def _q(x: float) -> float:
    """Snap to the 1/8 m layout grid (exact in float32)."""
    return round(float(x) / _Q) * _Q


# =========================================================================== materials


@dataclass(frozen=True)
class Material:
    name: str
    albedo: tuple[float, float, float]
    emissive: tuple[float, float, float] | None = None  # emissiveFactor, each in [0, 1]
    strength: float = 1.0  # KHR_materials_emissive_strength

    @property
    def radiance(self) -> tuple[float, float, float]:
        """Emitted radiance in W/(m^2 sr)."""
        if self.emissive is None:
            return (0.0, 0.0, 0.0)
        return tuple(c * self.strength for c in self.emissive)  # type: ignore[return-value]


def _mat(name, albedo, emissive=None, strength=1.0) -> Material:
    return Material(name, tuple(albedo), None if emissive is None else tuple(emissive), strength)


MATERIALS = {
    m.name: m
    for m in [
        # ground
        _mat("asphalt", (0.20, 0.20, 0.21)),
        _mat("pavement", (0.42, 0.40, 0.37)),
        _mat("water", (0.20, 0.23, 0.26)),
        # buildings
        _mat("concrete", (0.55, 0.54, 0.50)),
        _mat("brick", (0.45, 0.28, 0.22)),
        _mat("plaster", (0.66, 0.61, 0.52)),
        _mat("glass", (0.30, 0.35, 0.40)),
        _mat("stone", (0.50, 0.47, 0.42)),
        _mat("roof_metal", (0.48, 0.49, 0.51)),
        _mat("steel_red", (0.55, 0.24, 0.20)),
        _mat("steel_blue", (0.22, 0.33, 0.52)),
        _mat("crane_yellow", (0.62, 0.48, 0.20)),
        # emissive signs: radiance = emissiveFactor * strength, 5..50 W/(m^2 sr)
        _mat("sign_pink", (0.5, 0.5, 0.5), (1.0, 0.18, 0.55), 30.0),
        _mat("sign_cyan", (0.5, 0.5, 0.5), (0.15, 0.85, 1.0), 25.0),
        _mat("sign_amber", (0.5, 0.5, 0.5), (1.0, 0.55, 0.12), 20.0),
        _mat("sign_white", (0.5, 0.5, 0.5), (1.0, 0.95, 0.85), 12.0),
        _mat("sign_green", (0.5, 0.5, 0.5), (0.30, 1.0, 0.40), 15.0),
        # delft
        _mat("delft_building", (0.45, 0.32, 0.26)),
        _mat("delft_road", (0.22, 0.22, 0.23)),
        _mat("delft_landuse", (0.36, 0.33, 0.28)),
        _mat("delft_plantcover", (0.22, 0.32, 0.20)),
        _mat("delft_water", (0.20, 0.23, 0.26)),
        _mat("delft_wall", (0.42, 0.40, 0.36)),
        _mat("delft_bridge", (0.40, 0.40, 0.40)),
        _mat("delft_ground", (0.25, 0.25, 0.22)),
    ]
}
SIGN_MATERIALS = ("sign_pink", "sign_cyan", "sign_amber", "sign_white", "sign_green")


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


# =========================================================================== TOML output


def _tv(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            raise ValueError("non-finite value in TOML")
        f = round(f, 6) + 0.0  # tidy, and no "-0.0"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_tv(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml(header: str, top: dict, tables: list[tuple[str, dict]], arrays: list[tuple[str, list[dict]]] = ()) -> str:
    lines = [f"# {line}".rstrip() for line in header.strip().splitlines()]
    if top:
        lines.append("")
    for k, v in top.items():
        lines.append(f"{k} = {_tv(v)}")
    for name, t in tables:
        lines.append("")
        lines.append(f"[{name}]")
        for k, v in t.items():
            lines.append(f"{k} = {_tv(v)}")
    for name, items in arrays:
        for t in items:
            lines.append("")
            lines.append(f"[[{name}]]")
            for k, v in t.items():
                lines.append(f"{k} = {_tv(v)}")
    return "\n".join(lines) + "\n"


def _zone_toml(name: str, description: str, bounds, geometry: list[str], datum=None) -> str:
    x0, z0, x1, z1 = bounds
    tables = [("bounds", {"x0": float(x0), "z0": float(z0), "x1": float(x1), "z1": float(z1)})]
    if datum is not None:
        tables.append(("datum", datum))
    tables += [
        ("bake", {"seed": 1}),
        ("quality.preview", {"samples": PREVIEW_SAMPLES}),
        ("quality.final", {"samples": FINAL_SAMPLES}),
    ]
    top = {"resolution": RESOLUTION, "levels": LEVELS, "geometry": geometry}
    return _toml(f'Example zone "{name}" written by {_GENERATOR}.\n{description}', top, tables)


def _lighting_toml(zone: str, tod: str, points: list[dict], spots: list[dict]) -> str:
    """dawn / noon / night lighting; local lights only at night."""
    if tod == "dawn":
        header = "Dawn: low warm sun in the east-north-east, warm gradient sky."
        tables = [
            ("sun", {"azimuth": 78.0, "elevation": 8.0, "irradiance": 350.0,
                     "color": [1.0, 0.62, 0.36], "angular_radius": 0.27}),
            ("sky", {"type": "gradient", "zenith": [3.5, 4.6, 7.8],
                     "horizon": [9.0, 6.6, 4.4], "ground": [1.4, 1.2, 1.0]}),
        ]
        return _toml(f"{zone}: {header}", {}, tables)
    if tod == "noon":
        header = "Noon: high sun in the south, blue gradient sky (about 80 W/m^2 diffuse)."
        tables = [
            ("sun", {"azimuth": 180.0, "elevation": 60.0, "irradiance": 950.0,
                     "color": [1.0, 0.97, 0.92], "angular_radius": 0.27}),
            ("sky", {"type": "gradient", "zenith": [14.0, 22.0, 40.0],
                     "horizon": [30.0, 34.0, 38.0], "ground": [16.0, 15.0, 13.0]}),
        ]
        return _toml(f"{zone}: {header}", {}, tables)
    if tod == "night":
        header = ("Night: no sun, dark sky with orange sky glow at the horizon; street lamps\n"
                  "(point lights) and spot lights near signs and streets.")
        tables = [("sky", {"type": "gradient", "zenith": [0.0005, 0.0007, 0.0015],
                           "horizon": [0.004, 0.003, 0.002], "ground": [0.0005, 0.0005, 0.0005]})]
        arrays = [("point_lights", points), ("spot_lights", spots)]
        return _toml(f"{zone}: {header}", {}, tables, arrays)
    raise ValueError(tod)


def _write_lighting(zdir: Path, zone: str, points: list[dict], spots: list[dict]) -> None:
    for tod in TIMES_OF_DAY:
        _write_bytes(zdir / "lighting" / f"{tod}.toml",
                     _lighting_toml(zone, tod, points, spots).encode("utf-8"))


# =========================================================================== procedural city


@dataclass
class _Facade:
    """A street-facing wall rectangle that can carry a sign."""

    host: int  # index into City.occ
    axis: int  # 0: wall plane x = const, 2: wall plane z = const
    sign: float  # outward direction along that axis (+1 / -1)
    plane: float
    lo: float  # extent along the other horizontal axis
    hi: float
    y_top: float  # exposed up to this height


class City:
    """Builds one procedural zone: solids, ground grid, signs, lights."""

    def __init__(self, name: str, seed: int, size_x: float, size_z: float):
        self.name = name
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        hx, hz = size_x / 2, size_z / 2
        self.bounds = (-hx, -hz, hx, hz)
        self.solid: dict[str, MeshBuilder] = {}
        self.signs: dict[str, MeshBuilder] = {}
        self.occ: list[tuple[float, float, float, float, float, float]] = []  # AABBs of solids
        self.facades: list[_Facade] = []
        self.sign_list: list[dict] = []
        self.points: list[dict] = []
        self.spots: list[dict] = []
        self.features: dict[str, int] = {}
        self.blocks: list[tuple[float, float, float, float]] = []
        self.x_streets: list[tuple[float, float]] = []  # streets running along z, (x0, x1)
        self.z_streets: list[tuple[float, float]] = []  # streets running along x, (z0, z1)
        self.water_z: float | None = None  # harbour: z beyond which the ground is water
        self.extra_ground_lines: list[float] = []

    # ------------------------------------------------------------------ helpers
    def uni(self, lo, hi) -> float:
        return _q(self.rng.uniform(lo, hi))

    def pick(self, items):
        return items[int(self.rng.integers(len(items)))]

    def _mesh(self, table: dict, material: str) -> MeshBuilder:
        if material not in table:
            table[material] = MeshBuilder()
        return table[material]

    def _count(self, feature: str) -> None:
        self.features[feature] = self.features.get(feature, 0) + 1

    def box(self, material, x0, x1, y0, y1, z0, z1, table=None) -> int:
        x0, x1, y0, y1, z0, z1 = (_q(v) for v in (x0, x1, y0, y1, z0, z1))
        assert x1 > x0 and y1 > y0 and z1 > z0, (x0, x1, y0, y1, z0, z1)
        self._mesh(self.solid if table is None else table, material).box(x0, x1, y0, y1, z0, z1)
        self.occ.append((x0, y0, z0, x1, y1, z1))
        return len(self.occ) - 1

    def free(self, aabb, clearance=0.0, ignore: Iterable[int] = ()) -> bool:
        x0, y0, z0, x1, y1, z1 = aabb
        ign = set(ignore)
        for i, (a0, b0, c0, a1, b1, c1) in enumerate(self.occ):
            if i in ign:
                continue
            if (x0 < a1 + clearance and x1 > a0 - clearance and y0 < b1 + clearance
                    and y1 > b0 - clearance and z0 < c1 + clearance and z1 > c0 - clearance):
                return False
        return True

    def point_free(self, p, clearance) -> bool:
        return self.free((p[0], p[1], p[2], p[0], p[1], p[2]), clearance)

    # ------------------------------------------------------------------ layout
    def street_grid(self, block_x, block_z, street_w, z_hi=None) -> None:
        """Split the zone into blocks separated by streets (half streets at the edges)."""
        x0, z0, x1, z1 = self.bounds
        xs, self.x_streets = self._split(x0, x1, block_x, street_w)
        zs, self.z_streets = self._split(z0, z1 if z_hi is None else z_hi, block_z, street_w)
        self.blocks = [(a, b, c, d) for (c, d) in zs for (a, b) in xs]

    def _split(self, lo, hi, block, street):
        blocks, streets = [], []
        pos = _q(lo + self.rng.uniform(*street) / 2)
        streets.append((lo, pos))
        while True:
            b = self.uni(*block)
            w = self.uni(*street)
            if pos + b + w / 2 > hi - block[0] * 0.6:
                end = _q(hi - w / 2)
                if end - pos >= block[0] * 0.6:
                    blocks.append((pos, end))
                    streets.append((end, hi))
                else:  # widen the last street instead of a sliver block
                    streets[-1] = (streets[-1][0], hi)
                break
            blocks.append((pos, pos + b))
            streets.append((pos + b, pos + b + w))
            pos = pos + b + w
        return blocks, streets

    # ------------------------------------------------------------------ building types
    def facade_faces(self, host, x0, x1, z0, z1, y_top, sides="xz") -> None:
        """Register the four (or some) walls of an isolated box as sign carriers."""
        if "x" in sides:
            self.facades.append(_Facade(host, 0, -1.0, x0, z0, z1, y_top))
            self.facades.append(_Facade(host, 0, +1.0, x1, z0, z1, y_top))
        if "z" in sides:
            self.facades.append(_Facade(host, 2, -1.0, z0, x0, x1, y_top))
            self.facades.append(_Facade(host, 2, +1.0, z1, x0, x1, y_top))

    def tower(self, x0, x1, z0, z1, height, materials, tiers=1, roof_box=True) -> None:
        """A tower with up to three setback tiers (each tier rests on the one below)."""
        mats = list(materials)
        y0 = _BURY
        fx0, fx1, fz0, fz1 = x0, x1, z0, z1
        tops = [height]
        if tiers >= 2:
            tops = [_q(height * self.rng.uniform(0.35, 0.55))]
            if tiers >= 3:
                tops.append(_q(height * self.rng.uniform(0.65, 0.8)))
            tops.append(height)
        for t, top in enumerate(tops):
            host = self.box(mats[t % len(mats)], fx0, fx1, y0, top, fz0, fz1)
            if t == 0:
                self.facade_faces(host, fx0, fx1, fz0, fz1, top)
            y0 = top
            ix = min(self.uni(2.0, 5.0), (fx1 - fx0 - 8.0) / 2)
            iz = min(self.uni(2.0, 5.0), (fz1 - fz0 - 8.0) / 2)
            if ix < 1.0 or iz < 1.0:
                break
            fx0, fx1, fz0, fz1 = _q(fx0 + ix), _q(fx1 - ix), _q(fz0 + iz), _q(fz1 - iz)
        if roof_box and (fx1 - fx0) > 8 and (fz1 - fz0) > 8:
            w = self.uni(3.0, min(8.0, (fx1 - fx0) / 2))
            d = self.uni(3.0, min(8.0, (fz1 - fz0) / 2))
            cx = self.uni(fx0 + w / 2 + 1.0, fx1 - w / 2 - 1.0)
            cz = self.uni(fz0 + d / 2 + 1.0, fz1 - d / 2 - 1.0)
            self.box("roof_metal", cx - w / 2, cx + w / 2, y0, y0 + self.uni(2.5, 4.5), cz - d / 2, cz + d / 2)
        self._count("tower")

    def fill_towers(self, blk, heights, materials, tiers=(1, 2, 3), gap=(6.0, 12.0)) -> None:
        bx0, bx1, bz0, bz1 = blk
        nx = 2 if bx1 - bx0 > 56 else 1
        nz = 2 if bz1 - bz0 > 56 else 1
        gx = self.uni(*gap) if nx == 2 else 0.0
        gz = self.uni(*gap) if nz == 2 else 0.0
        sx = _q(bx0 + self.rng.uniform(0.4, 0.6) * (bx1 - bx0 - gx)) if nx == 2 else bx1
        sz = _q(bz0 + self.rng.uniform(0.4, 0.6) * (bz1 - bz0 - gz)) if nz == 2 else bz1
        lots_x = [(bx0, sx)] + ([(sx + gx, bx1)] if nx == 2 else [])
        lots_z = [(bz0, sz)] + ([(sz + gz, bz1)] if nz == 2 else [])
        for (lx0, lx1) in lots_x:
            for (lz0, lz1) in lots_z:
                inset = self.uni(1.0, 4.0)
                x0, x1, z0, z1 = lx0 + inset, lx1 - inset, lz0 + inset, lz1 - inset
                if x1 - x0 < 10 or z1 - z0 < 10:
                    continue
                h = _q(max(6.0, self.pick(heights)()))
                t = int(self.pick(tiers)) if h > 30 else 1
                mats = [materials[int(i)] for i in self.rng.permutation(len(materials))]
                self.tower(x0, x1, z0, z1, h, mats, tiers=t)

    def row(self, x0, x1, z_front, depth_range, face, heights, materials, y_sign_min=2.5) -> None:
        """Terraced houses along x, front walls flush at z_front, facing ``face`` (+1/-1 in z).

        Neighbours touch, but heights and depths differ by >= 0.5 m, so no two solids
        share an edge.
        """
        x = x0
        prev_h = prev_d = None
        while x < x1 - 1e-9:
            w = self.uni(6.0, 14.0)
            if x1 - (x + w) < 6.0:
                w = x1 - x
            while True:
                h = _q(self.pick(heights)())
                d = self.uni(*depth_range)
                if prev_h is None or (abs(h - prev_h) >= 0.5 and abs(d - prev_d) >= 0.5):
                    break
            if face < 0:  # front at z_front facing -z, house extends to +z
                za, zb = z_front, z_front + d
            else:
                za, zb = z_front - d, z_front
            host = self.box(self.pick(materials), x, x + w, _BURY, h, za, zb)
            self.facades.append(_Facade(host, 2, float(face), z_front, x, x + w, h))
            prev_h, prev_d = h, d
            x = _q(x + w)
        self._count("row")

    def fill_rows(self, blk, heights, materials) -> None:
        bx0, bx1, bz0, bz1 = blk
        depth = bz1 - bz0
        if depth >= 30:
            d = (min(14.0, depth / 2 - 3.0), min(17.0, depth / 2 - 2.0))
            d = (max(6.0, d[0]), max(7.0, d[1]))
            self.row(bx0, bx1, bz0, d, -1, heights, materials)
            self.row(bx0, bx1, bz1, d, +1, heights, materials)
        else:
            self.row(bx0, bx1, bz0, (max(6.0, depth - 4.0), max(6.5, depth - 1.0)), -1, heights, materials)

    def fill_alley(self, blk, heights, materials) -> None:
        """Two rows back to back with a narrow through-alley (2-3 m) between them."""
        bx0, bx1, bz0, bz1 = blk
        w = self.uni(2.0, 3.0)
        mid = _q(0.5 * (bz0 + bz1) + self.rng.uniform(-2, 2))
        a0, a1 = _q(mid - w / 2), _q(mid + w / 2)
        # the alley-side walls are flush, so both rows get a fixed depth
        # street walls are flush; alley walls step back 0 / 0.5 / 1 m so that neighbours
        # (which touch) never share an edge
        for (z0, z1, face) in ((bz0, a0, -1), (a1, bz1, +1)):
            x = bx0
            prev_h = prev_r = None
            while x < bx1 - 1e-9:
                ww = self.uni(8.0, 16.0)
                if bx1 - (x + ww) < 8.0:
                    ww = bx1 - x
                while True:
                    h = _q(self.pick(heights)())
                    r = self.pick((0.0, 0.5, 1.0))
                    if prev_h is None or (abs(h - prev_h) >= 0.5 and r != prev_r):
                        break
                za, zb = (z0, z1 - r) if face < 0 else (z0 + r, z1)
                host = self.box(self.pick(materials), x, x + ww, _BURY, h, za, zb)
                self.facades.append(_Facade(host, 2, float(face), za if face < 0 else zb, x, x + ww, h))
                # alley walls carry blade signs well
                self.facades.append(_Facade(host, 2, float(-face), zb if face < 0 else za, x, x + ww, min(h, 8.0)))
                prev_h, prev_r = h, r
                x = _q(x + ww)
        # lamps in the alley
        n = max(1, int((bx1 - bx0) // 25))
        for i in range(n):
            px = _q(bx0 + (i + 0.5) * (bx1 - bx0) / n)
            self.points.append({"position": [px, 4.0, _q(mid)], "color": [1.0, 0.78, 0.5], "power": 40.0})
        self._count("alley")

    def fill_courtyard(self, blk, height, material) -> None:
        bx0, bx1, bz0, bz1 = blk
        wing = self.uni(9.0, 13.0)
        inner = (_q(bx0 + wing), _q(bx1 - wing), _q(bz0 + wing), _q(bz1 - wing))
        assert inner[1] - inner[0] >= 8 and inner[3] - inner[2] >= 8, "courtyard block too small"
        height = _q(height)
        self._mesh(self.solid, material).ring((bx0, bx1, bz0, bz1), inner, _BURY, height)
        # occupancy: the four wings
        for (x0, x1, z0, z1) in ((bx0, bx1, bz0, inner[2]), (bx0, bx1, inner[3], bz1),
                                 (bx0, inner[0], inner[2], inner[3]), (inner[1], bx1, inner[2], inner[3])):
            self.occ.append((x0, _BURY, z0, x1, height, z1))
        host = len(self.occ) - 4
        self.facades.append(_Facade(host, 2, -1.0, bz0, bx0, bx1, height))
        self.facades.append(_Facade(host + 1, 2, +1.0, bz1, bx0, bx1, height))
        # something in the yard, and a lamp
        cx, cz = _q(0.5 * (inner[0] + inner[1])), _q(0.5 * (inner[2] + inner[3]))
        self.box("stone", cx - 1.5, cx + 1.5, _BURY, 1.0, cz - 1.5, cz + 1.5)  # fountain basin
        self.points.append({"position": [_q(inner[0] + 3.0), 3.5, _q(inner[2] + 3.0)],
                            "color": [1.0, 0.85, 0.65], "power": 60.0})
        self._count("courtyard")

    def fill_gate(self, blk, height, material, passage_w=6.0, passage_h=5.0) -> None:
        """Underpass: a building whose ground floor has a through-passage along z."""
        bx0, bx1, bz0, bz1 = blk
        if bx1 - bx0 > 44:  # keep the gate building narrow; rows fill the rest
            gx0 = _q(0.5 * (bx0 + bx1) - 20.0)
            gx1 = _q(gx0 + 40.0)
            side = [lambda: self.rng.uniform(8, 16)]
            if gx0 - 2.0 - bx0 >= 6.0:
                self.row(bx0, gx0 - 2.0, bz0, (10.0, 14.0), -1, side, [material])
            if bx1 - gx1 - 2.0 >= 6.0:
                self.row(gx1 + 2.0, bx1, bz0, (10.0, 14.0), -1, side, [material])
        else:
            gx0, gx1 = bx0, bx1
        xa = _q(0.5 * (gx0 + gx1) - passage_w / 2)
        xb = _q(xa + passage_w)
        height = _q(height)
        y = _BURY
        profile = [(gx0, y, bz0), (xa, y, bz0), (xa, passage_h, bz0), (xb, passage_h, bz0),
                   (xb, y, bz0), (gx1, y, bz0), (gx1, height, bz0), (gx0, height, bz0)]
        self._mesh(self.solid, material).extrude(profile, (0.0, 0.0, bz1 - bz0))
        self.occ += [(gx0, y, bz0, xa, height, bz1), (xb, y, bz0, gx1, height, bz1),
                     (xa, passage_h, bz0, xb, height, bz1)]
        self.facades.append(_Facade(len(self.occ) - 3, 2, -1.0, bz0, gx0, xa, height))
        self.facades.append(_Facade(len(self.occ) - 2, 2, +1.0, bz1, xb, gx1, height))
        mid = _q(0.5 * (xa + xb))
        for f in (0.25, 0.75):
            self.points.append({"position": [mid, _q(passage_h - 1.5), _q(bz0 + f * (bz1 - bz0))],
                                "color": [1.0, 0.9, 0.75], "power": 50.0})
        self._count("underpass")

    def fill_plaza(self, blk) -> None:
        """Open square: a market hall roof on four pillars (a shelter) and two kiosks."""
        bx0, bx1, bz0, bz1 = blk
        cx, cz = _q(0.5 * (bx0 + bx1)), _q(0.5 * (bz0 + bz1))
        hw = min(12.0, (bx1 - bx0) / 2 - 4)
        hd = min(8.0, (bz1 - bz0) / 2 - 4)
        roof_y = 5.0
        for sx in (-1, 1):
            for sz in (-1, 1):
                px, pz = cx + sx * (hw - 1.5), cz + sz * (hd - 1.5)
                self.box("stone", px - 0.4, px + 0.4, _BURY, roof_y, pz - 0.4, pz + 0.4)
        self.box("roof_metal", cx - hw, cx + hw, roof_y, roof_y + 0.5, cz - hd, cz + hd)
        self.spots.append({"position": [cx, _q(roof_y - 0.3), cz], "direction": [0.0, -1.0, 0.0],
                           "color": [1.0, 0.92, 0.8], "power": 300.0, "outer_angle": 60.0, "inner_angle": 45.0})
        for k, (kx, kz) in enumerate(((bx0 + 4, bz0 + 4), (bx1 - 7, bz1 - 6))):
            host = self.box("plaster", kx, kx + 3, _BURY, 3.0, kz, kz + 2.5)
            self.facade_faces(host, _q(kx), _q(kx + 3), _q(kz), _q(kz + 2.5), 3.0, sides="z")
        self._count("plaza")

    def footbridge(self, deck_y=6.5) -> None:
        """Pedestrian bridge over the widest interior street: deck on two stair towers."""
        x0, z0, x1, z1 = self.bounds
        cands = [(b - a, 0, (a, b)) for (a, b) in self.x_streets if a > x0 and b < x1]
        cands += [(b - a, 2, (a, b)) for (a, b) in self.z_streets if a > z0 and b < z1]
        if not cands:
            return
        cands.sort(key=lambda c: (-c[0], c[1], c[2]))
        width, axis, (s0, s1) = cands[0]
        # position along the street: the middle of a block that borders it
        if axis == 0:
            along = sorted({(b[2], b[3]) for b in self.blocks if abs(b[1] - s0) < 1e-6})
        else:
            along = sorted({(b[0], b[1]) for b in self.blocks if abs(b[3] - s0) < 1e-6})
        if not along:
            return
        a0, a1 = along[int(self.rng.integers(len(along)))]
        c = _q(0.5 * (a0 + a1))
        d0, d1 = _q(s0 + 1.0), _q(s1 - 1.0)  # deck span across the street

        def place(u0, u1, v0, v1, y0, y1, mat):
            if axis == 0:
                return self.box(mat, u0, u1, y0, y1, v0, v1)
            return self.box(mat, v0, v1, y0, y1, u0, u1)

        pw = 2.5 if width >= 14.0 else 1.0  # pillar (stair tower) width
        place(d0 + 0.5, d0 + 0.5 + pw, c - 1.25, c + 1.25, _BURY, deck_y, "concrete")
        place(d1 - 0.5 - pw, d1 - 0.5, c - 1.25, c + 1.25, _BURY, deck_y, "concrete")
        place(d0, d1, c - 1.75, c + 1.75, deck_y, deck_y + 0.8, "steel_blue")
        mid = _q(0.5 * (s0 + s1))
        pos = [mid, 3.0, c] if axis == 0 else [c, 3.0, mid]
        self.points.append({"position": pos, "color": [1.0, 0.85, 0.6], "power": 60.0})
        self._count("bridge")

    # ------------------------------------------------------------------ signs and lights
    def add_signs(self, n, big=False) -> None:
        order = self.rng.permutation(len(self.facades))
        placed = 0
        for fi in order:
            if placed >= n:
                break
            f = self.facades[int(fi)]
            span = f.hi - f.lo
            if span < 4.0 or f.y_top < 5.0:
                continue
            blade = bool(self.rng.random() < 0.4)
            mat = SIGN_MATERIALS[int(self.rng.integers(len(SIGN_MATERIALS)))]
            if blade:
                sw, sh, out = 0.3, self.uni(2.0, 4.0), self.uni(1.0, 1.5)
            else:
                sw = self.uni(3.0, min(12.0 if big else 8.0, span - 1.0))
                sh = self.uni(1.0, 3.0 if big else 2.0)
                out = 0.25
            y_hi = min(f.y_top - 1.0, 14.0 if not big else 30.0)
            if y_hi - sh < 3.0:
                continue
            y0 = self.uni(3.0, y_hi - sh)
            c = self.uni(f.lo + sw / 2 + 0.5, f.hi - sw / 2 - 0.5)
            u0, u1 = _q(c - sw / 2), _q(c + sw / 2)
            w0, w1 = (f.plane, f.plane + out) if f.sign > 0 else (f.plane - out, f.plane)
            w0, w1 = _q(w0), _q(w1)
            y1 = _q(y0 + sh)
            aabb = (w0, y0, u0, w1, y1, u1) if f.axis == 0 else (u0, y0, w0, u1, y1, w1)
            if u0 <= f.lo or u1 >= f.hi or not self.free(aabb, 0.5, ignore=[f.host]):
                continue
            self.box(mat, *(aabb[0], aabb[3], aabb[1], aabb[4], aabb[2], aabb[5]), table=self.signs)
            centre = [(aabb[0] + aabb[3]) / 2, (aabb[1] + aabb[4]) / 2, (aabb[2] + aabb[5]) / 2]
            normal = [0.0, 0.0, 0.0]
            normal[f.axis] = f.sign
            self.sign_list.append({"centre": centre, "normal": normal, "material": mat})
            placed += 1
        self.features["sign"] = placed

    def add_street_lights(self, spacing=32.0, height=6.0, max_points=14, max_spots=6) -> None:
        x0, z0, x1, z1 = self.bounds
        cands = []
        for axis, streets, (lo, hi) in ((0, self.x_streets, (z0, z1)), (2, self.z_streets, (x0, x1))):
            for (a, b) in streets:
                if a <= (x0 if axis == 0 else z0) or b >= (x1 if axis == 0 else z1):
                    continue  # edge half-streets
                off = (b - a) / 2 - 2.0
                n = int((hi - lo) // spacing)
                for i in range(n):
                    t = _q(lo + (i + 0.5) * (hi - lo) / n)
                    side = off if i % 2 else -off
                    s = _q((a + b) / 2 + side)
                    cands.append([s, height, t] if axis == 0 else [t, height, s])
        order = self.rng.permutation(len(cands))
        chosen = []
        for i in order:
            p = cands[int(i)]
            if not self.point_free(p, 1.5):
                continue
            if any((p[0] - q[0]) ** 2 + (p[2] - q[2]) ** 2 < (spacing * 0.8) ** 2 for q in chosen):
                continue
            chosen.append(p)
            if len(chosen) >= max_points + max_spots:
                break
        for k, p in enumerate(chosen):
            if k < max_points:
                self.points.append({"position": p, "color": [1.0, 0.72, 0.42], "power": 150.0})
            else:
                self.spots.append({"position": [p[0], p[1] + 2.0, p[2]], "direction": [0.0, -1.0, 0.0],
                                   "color": [0.9, 0.95, 1.0], "power": 400.0,
                                   "outer_angle": 55.0, "inner_angle": 35.0})
        # facade washers below a few signs, aimed up at the sign
        for s in self.sign_list[:4]:
            c, n = s["centre"], s["normal"]
            p = [_q(c[0] + 2.5 * n[0]), _q(max(1.0, c[1] - 2.5)), _q(c[2] + 2.5 * n[2])]
            if not self.point_free(p, 0.5):
                continue
            d = [round(c[i] - p[i], 3) for i in range(3)]
            self.spots.append({"position": p, "direction": d, "color": [1.0, 1.0, 1.0],
                               "power": 120.0, "outer_angle": 30.0, "inner_angle": 20.0})

    # ------------------------------------------------------------------ ground
    def ground(self) -> dict[str, MeshBuilder]:
        x0, z0, x1, z1 = self.bounds
        m = _GROUND_MARGIN
        xs = {x0 - m, x1 + m, x0, x1}
        zs = {z0 - m, z1 + m, z0, z1}
        for (a, b, c, d) in self.blocks:
            xs |= {a, b}
            zs |= {c, d}
        zs |= set(self.extra_ground_lines)
        xs, zs = sorted(xs), sorted(zs)
        out: dict[str, MeshBuilder] = {}
        up = (0.0, 1.0, 0.0)
        for i in range(len(xs) - 1):
            for j in range(len(zs) - 1):
                cx, cz = 0.5 * (xs[i] + xs[i + 1]), 0.5 * (zs[j] + zs[j + 1])
                if self.water_z is not None and cz > self.water_z:
                    mat = "water"
                elif any(a < cx < b and c < cz < d for (a, b, c, d) in self.blocks):
                    mat = "pavement"
                else:
                    mat = "asphalt"
                self._mesh(out, mat).face(
                    [(xs[i], 0.0, zs[j]), (xs[i + 1], 0.0, zs[j]), (xs[i + 1], 0.0, zs[j + 1]),
                     (xs[i], 0.0, zs[j + 1])], up)
        return out

    # ------------------------------------------------------------------ output
    def write(self, zdir: Path, description: str) -> dict:
        geo = zdir / "geometry"
        stats = {
            "ground": _write_glb(geo / "ground.glb", self.ground()),
            "buildings": _write_glb(geo / "buildings.glb", self.solid),
            "signs": _write_glb(geo / "signs.glb", self.signs),
        }
        _write_bytes(zdir / "zone.toml", _zone_toml(
            self.name, description, self.bounds,
            ["geometry/ground.glb", "geometry/buildings.glb", "geometry/signs.glb"]).encode("utf-8"))
        _write_lighting(zdir, self.name, self.points, self.spots)
        stats["features"] = dict(sorted(self.features.items()))
        stats["bounds"] = self.bounds
        return stats


# ---------------------------------------------------------------------------- zones


def _height_sampler(rng, kind):
    """Callables drawing building heights (metres)."""
    if kind == "oldtown":
        return [lambda: rng.uniform(8.0, 14.0), lambda: rng.uniform(10.0, 20.0)]
    if kind == "harbour":
        return [lambda: rng.uniform(8.0, 14.0), lambda: rng.uniform(12.0, 24.0), lambda: rng.uniform(28.0, 60.0)]
    if kind == "downtown":
        return [lambda: rng.uniform(18.0, 45.0), lambda: rng.uniform(30.0, 70.0),
                lambda: rng.uniform(45.0, 90.0), lambda: rng.uniform(70.0, 115.0)]
    raise ValueError(kind)


def _assign(city: City, required: list[tuple[str, Callable]]) -> dict[int, str]:
    """Pick a distinct block for each required feature (first block that fits, random order)."""
    order = [int(i) for i in city.rng.permutation(len(city.blocks))]
    taken: dict[int, str] = {}
    for feature, fits in required:
        for i in order:
            if i not in taken and fits(city.blocks[i]):
                taken[i] = feature
                break
        else:
            raise RuntimeError(f"{city.name}: no block fits feature {feature!r}")
    return taken


def _dims(blk):
    return blk[1] - blk[0], blk[3] - blk[2]


def _gen_oldtown() -> City:
    c = City("oldtown", seed=1101, size_x=256.0, size_z=256.0)
    c.street_grid(block_x=(34.0, 56.0), block_z=(30.0, 48.0), street_w=(7.0, 11.0))
    hs = _height_sampler(c.rng, "oldtown")
    mats = ["brick", "plaster", "stone"]
    need = [
        ("courtyard", lambda b: min(_dims(b)) >= 34),
        ("gate", lambda b: _dims(b)[0] >= 22 and _dims(b)[1] <= 48),
        ("alley", lambda b: _dims(b)[1] >= 24),
        ("plaza", lambda b: min(_dims(b)) >= 26),
        ("church", lambda b: min(_dims(b)) >= 28),
    ]
    special = _assign(c, need)
    for i, blk in enumerate(c.blocks):
        kind = special.get(i)
        if kind == "courtyard":
            c.fill_courtyard(blk, c.uni(12.0, 18.0), "plaster")
        elif kind == "gate":
            c.fill_gate(blk, c.uni(12.0, 16.0), "stone")
        elif kind == "alley":
            c.fill_alley(blk, hs, mats)
        elif kind == "plaza":
            c.fill_plaza(blk)
        elif kind == "church":
            bx0, bx1, bz0, bz1 = blk
            cx, cz = _q((bx0 + bx1) / 2), _q((bz0 + bz1) / 2)
            nave = c.box("stone", bx0 + 3, bx1 - 3, _BURY, 18.0, cz - 7, cz + 7)
            c.facade_faces(nave, _q(bx0 + 3), _q(bx1 - 3), cz - 7, cz + 7, 18.0, sides="z")
            # bell tower on the nave's west end, tall slender spire on top
            tx = _q(bx0 + 4)
            c.box("stone", tx, tx + 8, 18.0, 42.0, cz - 4, cz + 4)
            c.box("roof_metal", tx + 2, tx + 6, 42.0, 58.0, cz - 2, cz + 2)
            c._count("church")
        else:
            c.fill_rows(blk, hs, mats)
    c.footbridge(deck_y=6.0)
    c.add_signs(16)
    c.add_street_lights(spacing=28.0, height=5.5)
    return c


def _gen_harbour() -> City:
    c = City("harbour", seed=2203, size_x=384.0, size_z=320.0)
    _, z0, _, z1 = c.bounds
    c.water_z = _q(z1 - 100.0)  # the southern 100 m is the harbour basin
    c.extra_ground_lines = [c.water_z]
    c.street_grid(block_x=(50.0, 80.0), block_z=(36.0, 60.0), street_w=(10.0, 18.0), z_hi=c.water_z - 14.0)
    hs = _height_sampler(c.rng, "harbour")
    mats = ["concrete", "brick", "glass"]
    need = [
        ("courtyard", lambda b: min(_dims(b)) >= 36),
        ("gate", lambda b: _dims(b)[0] >= 24 and _dims(b)[1] <= 60),
        ("alley", lambda b: _dims(b)[1] >= 24),
        ("towers", lambda b: True),
        ("towers", lambda b: True),
    ]
    special = _assign(c, need)
    for i, blk in enumerate(c.blocks):
        kind = special.get(i)
        bx0, bx1, bz0, bz1 = blk
        if kind == "courtyard":
            c.fill_courtyard(blk, c.uni(14.0, 20.0), "brick")
        elif kind == "gate":
            c.fill_gate(blk, c.uni(14.0, 20.0), "concrete", passage_w=7.0, passage_h=5.5)
        elif kind == "alley":
            c.fill_alley(blk, [hs[0], hs[1]], ["brick", "concrete"])
        elif kind == "towers":
            c.fill_towers(blk, [hs[2]], mats, tiers=(1, 2))
        elif bz1 > c.water_z - 80:  # quay side: warehouses and container stacks
            wz1 = _q(bz0 + (bz1 - bz0) * c.rng.uniform(0.45, 0.6))
            host = c.box("roof_metal" if c.rng.random() < 0.5 else "concrete",
                         bx0, bx1, _BURY, c.uni(9.0, 14.0), bz0, wz1)
            c.facade_faces(host, bx0, bx1, bz0, wz1, 9.0, sides="z")
            c._count("warehouse")
            z = _q(wz1 + 4.0)
            while z + 2.5 <= bz1:
                x = _q(bx0 + 1.0)
                while x + 12.25 <= bx1:
                    k = int(c.rng.integers(1, 5))
                    if c.rng.random() < 0.8:
                        c.box("steel_red" if c.rng.random() < 0.5 else "steel_blue",
                              x, x + 12.25, _BURY, 2.625 * k, z, z + 2.5)
                    x = _q(x + 12.75)
                z = _q(z + 3.0)
            c._count("container_yard")
        else:
            c.fill_rows(blk, [hs[0], hs[1]], ["brick", "concrete"])
    # quay edge: piers, cranes and a ship on the water
    x0, _, x1, _ = c.bounds
    for k in range(3):
        px = _q(x0 + (k + 0.5) * (x1 - x0) / 3 + c.rng.uniform(-20, 20))
        c.box("concrete", px - 5, px + 5, _BURY, 1.5, c.water_z - 2.0, c.water_z + 60.0)
        c._count("pier")
        # gantry crane on the pier: four legs, machine house, boom over the water
        cz0, cz1 = _q(c.water_z + 8.0), _q(c.water_z + 20.0)
        for lx in (px - 4.0, px + 3.0):
            for lz in (cz0, cz1 - 1.0):
                c.box("crane_yellow", lx, lx + 1.0, 1.5, 36.0, lz, lz + 1.0)
        c.box("crane_yellow", px - 4.5, px + 4.5, 36.0, 40.0, cz0 - 0.5, cz1 + 0.5)
        c.box("crane_yellow", px - 1.0, px + 1.0, 40.0, 41.5, cz0 - 12.0, cz1 + 30.0)
        c._count("crane")
    sx = _q(x0 + (x1 - x0) * 0.5)
    c.box("steel_blue", sx + 20, sx + 100, _BURY, 6.0, c.water_z + 70, c.water_z + 86)
    c.box("plaster", sx + 80, sx + 94, 6.0, 16.0, c.water_z + 72, c.water_z + 84)
    c._count("ship")
    c.footbridge(deck_y=6.5)
    c.add_signs(14, big=True)
    c.add_street_lights(spacing=36.0, height=7.0)
    # a few lights on the piers at night
    for k in range(3):
        c.spots.append({"position": [_q(x0 + (k + 0.5) * (x1 - x0) / 3), 12.0, _q(c.water_z + 40.0)],
                        "direction": [0.0, -1.0, 0.3], "color": [1.0, 0.85, 0.6], "power": 600.0,
                        "outer_angle": 50.0, "inner_angle": 30.0})
    return c


def _gen_downtown() -> City:
    c = City("downtown", seed=3307, size_x=512.0, size_z=512.0)
    c.street_grid(block_x=(54.0, 90.0), block_z=(50.0, 80.0), street_w=(14.0, 26.0))
    hs = _height_sampler(c.rng, "downtown")
    mats = ["glass", "concrete", "stone", "plaster"]
    need = [
        ("landmark", lambda b: min(_dims(b)) >= 50),
        ("courtyard", lambda b: min(_dims(b)) >= 40),
        ("gate", lambda b: _dims(b)[0] >= 30 and _dims(b)[1] <= 80),
        ("alley", lambda b: _dims(b)[1] >= 30),
        ("plaza", lambda b: min(_dims(b)) >= 30),
    ]
    special = _assign(c, need)
    for i, blk in enumerate(c.blocks):
        kind = special.get(i)
        bx0, bx1, bz0, bz1 = blk
        if kind == "landmark":
            cx, cz = (bx0 + bx1) / 2, (bz0 + bz1) / 2
            c.tower(_q(cx - 20), _q(cx + 20), _q(cz - 20), _q(cz + 20), 118.0, ["glass", "concrete"], tiers=3)
        elif kind == "courtyard":
            c.fill_courtyard(blk, c.uni(20.0, 32.0), "stone")
        elif kind == "gate":
            c.fill_gate(blk, c.uni(20.0, 35.0), "concrete", passage_w=8.0, passage_h=6.0)
        elif kind == "alley":
            c.fill_alley(blk, [hs[0], hs[1]], ["brick", "plaster", "concrete"])
        elif kind == "plaza":
            c.fill_plaza(blk)
        else:
            c.fill_towers(blk, hs, mats)
    # rooftop billboards along the roof edge of a few towers
    roofs = [i for i, o in enumerate(c.occ) if o[4] > 20 and (o[3] - o[0]) > 14 and (o[5] - o[2]) > 14]
    placed = 0
    for k in c.rng.permutation(len(roofs)):
        if placed >= 6:
            break
        host = roofs[int(k)]
        x0, y0, z0, x1, y1, z1 = c.occ[host]
        w = c.uni(8.0, min(14.0, x1 - x0 - 3))
        bx = c.uni(x0 + 1.0, x1 - 1.0 - w)
        bz = _q(z0 + 1.5) if c.rng.random() < 0.5 else _q(z1 - 2.0)
        aabb = (bx, y1, bz, bx + w, y1 + 4.0, bz + 0.5)
        if not c.free(aabb, 0.3, ignore=[host]):
            continue
        c.box(c.pick(SIGN_MATERIALS), bx, bx + w, y1, y1 + 4.0, bz, bz + 0.5, table=c.signs)
        c._count("billboard")
        placed += 1
    c.footbridge(deck_y=7.0)
    c.add_signs(24, big=True)
    c.add_street_lights(spacing=40.0, height=8.0, max_points=16, max_spots=8)
    return c


PROCEDURAL_ZONES = {
    "harbour": (_gen_harbour, "Procedural harbour: quay blocks, warehouses, container stacks, "
                              "piers with cranes, a ship, a basin (water ground), towers up to 60 m."),
    "oldtown": (_gen_oldtown, "Procedural old town: narrow streets, terraced houses, a church "
                              "with a 58 m spire, a plaza with a market-hall roof."),
    "downtown": (_gen_downtown, "Procedural downtown: wide streets, towers 20-118 m with setbacks, "
                                "rooftop billboards."),
}
_COMMON = ("Every zone has streets, a courtyard building, a narrow through-alley, an underpass "
           "(gate building), a footbridge and emissive signs.")


# =========================================================================== Delft


_DELFT_CLASSES = {  # CityJSON type -> (output file, material)
    "Building": ("buildings", "delft_building"),
    "Road": ("terrain", "delft_road"),
    "LandUse": ("terrain", "delft_landuse"),
    "PlantCover": ("terrain", "delft_plantcover"),
    "WaterBody": ("terrain", "delft_water"),
    "GenericCityObject": ("terrain", "delft_wall"),
    "Bridge": ("terrain", "delft_bridge"),
}


def _load_cityjson(path: Path):
    """Load with cjio (and triangulate if needed); returns the cjio CityJSON object."""
    with _pristine_json():  # undo cjio's global json patch on exit
        from cjio import cityjson

        with open(path, "r", encoding="utf-8") as f:
            cm = cityjson.reader(f)
        if not cm.is_triangulated():
            cm.triangulate(sloppy=True)  # mapbox_earcut; the shipped district is triangulated
        cm.decompress()
    return cm


def _object_triangles(geoms: list) -> list[list[int]]:
    tris: list[list[int]] = []

    def surfaces(g):
        t = g["type"]
        b = g["boundaries"]
        if t in ("MultiSurface", "CompositeSurface"):
            return b
        if t == "Solid":
            return [s for shell in b for s in shell]
        if t in ("MultiSolid", "CompositeSolid"):
            return [s for solid in b for shell in solid for s in shell]
        return []

    for g in geoms:
        for surf in surfaces(g):
            for ring in surf[:1]:  # triangulated: exterior ring only, 3 vertices
                if len(ring) == 3:
                    tris.append(list(ring))
    return tris


def _flat_mesh(V: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-triangle normals; vertices shared only where position and normal agree."""
    P = V[T]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    key = np.concatenate([T.reshape(-1, 1), np.repeat(np.round(n * 1e4).astype(np.int64), 3, axis=0)], axis=1)
    uniq, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    pos = V[T.reshape(-1)][first]
    nrm = np.repeat(n, 3, axis=0)[first]
    return pos.astype(np.float32), nrm.astype(np.float32), inv.reshape(-1, 3).astype(np.uint32)


def _signed_volume(P: np.ndarray) -> float:
    c = P.reshape(-1, 3).mean(axis=0)
    Q = P - c
    return float(np.einsum("ij,ij->i", Q[:, 0], np.cross(Q[:, 1], Q[:, 2])).sum() / 6.0)


def _make_delft(dest: Path, src: Path) -> dict:
    cm = _load_cityjson(src)
    j = cm.j
    epsg = cm.get_epsg()
    crs = f"EPSG:{epsg}" if epsg else "unknown"
    E = np.asarray(j["vertices"], dtype=np.float64)  # easting, northing, height

    objs = sorted(j["CityObjects"].items())  # deterministic order
    per_obj = []
    for oid, o in objs:
        if o.get("type") not in _DELFT_CLASSES:
            continue
        tris = np.asarray(_object_triangles(o.get("geometry", [])), dtype=np.int64).reshape(-1, 3)
        if len(tris):
            per_obj.append((oid, o["type"], tris))

    # origin: footprint centre (whole metres) at ground level (median road height, cm)
    used = np.unique(np.concatenate([t.reshape(-1) for _, _, t in per_obj]))
    lo, hi = E[used, :2].min(axis=0), E[used, :2].max(axis=0)
    ox, oy = float(round((lo[0] + hi[0]) / 2)), float(round((lo[1] + hi[1]) / 2))
    road_v = np.unique(np.concatenate([t.reshape(-1) for _, ty, t in per_obj if ty == "Road"]))
    oh = round(float(np.median(E[road_v, 2])), 2) + 0.0
    # local y-up: x = E - ox, y = H - oh, z = -(N - oy).  This is a rotation about x
    # (determinant +1), so the CityJSON winding (counter-clockwise seen from outside)
    # is kept; orientation is checked below anyway.
    V = np.stack([E[:, 0] - ox, E[:, 2] - oh, -(E[:, 1] - oy)], axis=1)

    groups: dict[tuple[str, str], list[np.ndarray]] = {}
    stats = {"buildings": 0, "buildings_closed": 0, "buildings_flipped": 0, "terrain_flipped": 0,
             "dropped_degenerate": 0, "dropped_duplicate": 0}
    seen: set[tuple[int, int, int]] = set()
    for oid, ty, T in per_obj:
        P = V[T]
        cr = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
        area = 0.5 * np.linalg.norm(cr, axis=1)
        keep = area > 1e-6
        stats["dropped_degenerate"] += int((~keep).sum())
        T, cr = T[keep], cr[keep]
        if ty == "Building":
            stats["buildings"] += 1
            T = _close_building(T, V, E)
            P = V[T]
            if _signed_volume(P) < 0:  # inward-facing shell: flip
                T = T[:, ::-1]
                stats["buildings_flipped"] += 1
            if _is_closed(T):
                stats["buildings_closed"] += 1
        else:
            # 2.5D terrain sheet (with vertical stitch walls): nothing may face down
            down = cr[:, 1] < -0.1 * np.linalg.norm(cr, axis=1)
            stats["terrain_flipped"] += int(down.sum())
            T = np.where(down[:, None], T[:, ::-1], T)
            # drop exact duplicates (bridge decks repeat some water triangles)
            k = [tuple(sorted(t)) for t in T.tolist()]
            dup = np.array([x in seen for x in k], dtype=bool)
            seen.update(k)
            stats["dropped_duplicate"] += int(dup.sum())
            T = T[~dup]
        file, mat = _DELFT_CLASSES[ty]
        groups.setdefault((file, mat), []).append(T)


    # bounds: footprint + 5 m, rounded outward to 10 m
    xz = np.stack([V[used, 0], V[used, 2]], axis=1)
    (mx0, mz0), (mx1, mz1) = xz.min(axis=0), xz.max(axis=0)
    bounds = (math.floor((mx0 - 5) / 10) * 10.0, math.floor((mz0 - 5) / 10) * 10.0,
              math.ceil((mx1 + 5) / 10) * 10.0, math.ceil((mz1 + 5) / 10) * 10.0)
    # ground plane: under the lowest terrain, covering bounds + margin
    gy = math.floor((float(V[used, 1].min()) - 0.1) * 100) / 100
    V, stats["skirt_triangles"] = _add_skirt(groups, V, gy)
    m = _GROUND_MARGIN
    gb = MeshBuilder()
    gb.face([(bounds[0] - m, gy, bounds[1] - m), (bounds[2] + m, gy, bounds[1] - m),
             (bounds[2] + m, gy, bounds[3] + m), (bounds[0] - m, gy, bounds[3] + m)], (0.0, 1.0, 0.0))

    zdir = dest / "zones" / "delft"
    geo = zdir / "geometry"
    counts = {"ground": _write_glb(geo / "ground.glb", {"delft_ground": gb})}
    for file in ("buildings", "terrain"):
        prims = []
        for (f, mat) in sorted(groups):
            if f != file:
                continue
            T = np.concatenate(groups[(f, mat)])
            pos, nrm, idx = _flat_mesh(V, T)
            prims.append((MATERIALS[mat], pos, nrm, idx))
        _write_bytes(geo / f"{file}.glb", _glb_bytes(prims))
        counts[file] = int(sum(len(p[3]) for p in prims))

    # lights at night: street lamps 6 m above road triangles, >= 35 m apart
    road_T = np.concatenate([t for (f, mat), ts in sorted(groups.items()) if mat == "delft_road" for t in ts])
    rc = V[road_T].mean(axis=1)
    rn = np.cross(V[road_T[:, 1]] - V[road_T[:, 0]], V[road_T[:, 2]] - V[road_T[:, 0]])
    big = (0.5 * np.linalg.norm(rn, axis=1) > 4.0) & (rn[:, 1] > 0.9 * np.linalg.norm(rn, axis=1))
    # (lamps over real road surface: not slivers, walls or skirts)
    rc = rc[big]
    rng = np.random.default_rng(4409)
    lamps: list[np.ndarray] = []
    for i in rng.permutation(len(rc)):
        p = rc[int(i)]
        if all(np.hypot(p[0] - q[0], p[2] - q[2]) >= 35.0 for q in lamps):
            lamps.append(p)
        if len(lamps) >= 28:
            break
    points, spots = [], []
    for k, p in enumerate(lamps):
        pos = [round(float(p[0]), 2), round(float(p[1]) + 6.0, 2), round(float(p[2]), 2)]
        if k % 3 != 2:
            points.append({"position": pos, "color": [1.0, 0.72, 0.42], "power": 150.0})
        else:
            spots.append({"position": pos, "direction": [0.0, -1.0, 0.0], "color": [0.9, 0.95, 1.0],
                          "power": 400.0, "outer_angle": 55.0, "inner_angle": 35.0})

    extent = j.get("metadata", {}).get("geographicalExtent")
    desc = (f"Real district of Delft (NL): 3D BGT / IMGeo CityJSON {j.get('version')} shipped with cjio "
            f"({len(objs)} city objects), see README.md.\n"
            f"Local frame: x = easting - {ox:g}, y = height - {oh:g}, z = -(northing - {oy:g}) "
            f"(footprint centre, median road height).\n"
            f"Buildings are LOD1 solids closed with floors; roads, land use, plant cover, water, walls "
            f"and bridges form a 2.5D terrain sheet; a ground plane lies at y = {gy:g} m.")
    _write_bytes(zdir / "zone.toml", _zone_toml(
        "delft", desc, bounds, ["geometry/ground.glb", "geometry/buildings.glb", "geometry/terrain.glb"],
        datum={"crs": crs, "origin": [ox, oy, oh]}).encode("utf-8"))
    _write_lighting(zdir, "delft", points, spots)
    _write_delft_notes(zdir, src, j, crs, (ox, oy, oh), extent, stats)
    stats.update(counts)
    stats["bounds"] = bounds
    stats["origin"] = (ox, oy, oh)
    stats["crs"] = crs
    return stats


def _close_building(T: np.ndarray, V: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Add a floor to an LOD1 building whose shell is open at the bottom.

    The floor is the flat roof's triangulation projected onto the bottom ring (every
    roof vertex has a bottom vertex with the same easting/northing), reversed.
    """
    P = V[T]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    edges = np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if (counts == 2).all():
        return T  # already closed
    ymin = float(V[np.unique(T), 1].min())
    roof = T[np.abs(n[:, 1]) > 0.99]
    roof = roof[V[roof][..., 1].min(axis=1) > ymin + 0.5]
    bottom = {}
    for vi in np.unique(T).tolist():
        if abs(V[vi, 1] - ymin) < 1e-6:
            bottom[(round(E[vi, 0] * 1000), round(E[vi, 1] * 1000))] = vi
    floor = []
    for t in roof.tolist():
        try:
            b = [bottom[(round(E[v, 0] * 1000), round(E[v, 1] * 1000))] for v in t]
        except KeyError:
            return T  # cannot close this one; leave it as it is
        floor.append([b[0], b[2], b[1]])
    if not floor:
        return T
    return np.concatenate([T, np.asarray(floor, dtype=np.int64)])


def _add_skirt(groups: dict, V: np.ndarray, gy: float) -> tuple[np.ndarray, int]:
    """Close the terrain sheet's open edges with vertical walls down to the ground plane.

    Without them a low ray could pass between the sheet's edge and the ground plane and
    hit the sheet from below (a back face: "inside solid") although it started in open
    air.  Edges continued by a building wall are left alone.  Each wall quad runs along its
    edge in the opposite direction to the sheet triangle, so it faces away from the sheet.
    Modifies ``groups`` in place; returns the extended vertex array and the triangle count.
    """
    keys = [k for k in sorted(groups) if k[0] == "terrain"]
    bkeys = [k for k in sorted(groups) if k[0] == "buildings"]
    T = np.concatenate([np.concatenate(groups[k]) for k in keys])
    owner = np.concatenate([np.full(sum(len(t) for t in groups[k]), i) for i, k in enumerate(keys)])
    B = np.concatenate([np.concatenate(groups[k]) for k in bkeys])
    d = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    own = np.tile(owner, 3)
    und = np.sort(d, axis=1)
    _, inv, cnt = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    once = cnt[inv.reshape(-1)] == 1
    bd = np.sort(np.concatenate([B[:, [0, 1]], B[:, [1, 2]], B[:, [2, 0]]]), axis=1)
    nv = len(V)
    in_building = np.isin(und[:, 0] * nv + und[:, 1], bd[:, 0] * nv + bd[:, 1])
    horiz = np.hypot(V[d[:, 0], 0] - V[d[:, 1], 0], V[d[:, 0], 2] - V[d[:, 1], 2]) > 1e-3
    sel = np.flatnonzero(once & ~in_building & horiz)
    if len(sel) == 0:
        return V, 0
    # one dropped copy per skirt vertex
    tops = np.unique(d[sel].reshape(-1))
    low = V[tops].copy()
    low[:, 1] = gy
    lid = np.full(nv, -1, dtype=np.int64)
    lid[tops] = nv + np.arange(len(tops))
    V = np.concatenate([V, low])
    a, b = d[sel, 0], d[sel, 1]
    quads = np.concatenate([np.stack([b, a, lid[a]], axis=1), np.stack([b, lid[a], lid[b]], axis=1)])
    qown = np.concatenate([own[sel], own[sel]])
    for i, k in enumerate(keys):
        groups[k].append(quads[qown == i])
    return V, int(len(quads))


def _is_closed(T: np.ndarray) -> bool:
    edges = np.sort(np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool((counts == 2).all())


def _write_delft_notes(zdir: Path, src: Path, j: dict, crs: str, origin, extent, stats) -> None:
    meta = j.get("metadata", {})
    lic_meta = meta.get("license") or meta.get("licence")
    sources = sorted({str(o.get("attributes", {}).get("bronhouder")) for o in j["CityObjects"].values()
                      if o.get("attributes", {}).get("bronhouder")})
    lines = [
        "# Zone \"delft\": provenance and licences",
        "",
        f"Geometry converted by `{_GENERATOR}` from `{src.name}`, the Delft example district",
        "distributed with cjio (https://github.com/cityjson/cjio), TU Delft 3D geoinformation group.",
        "",
        "## Data",
        "",
        "- Content: 3D BGT (Basisregistratie Grootschalige Topografie, IMGeo namespace `NL.IMGeo`),",
        "  LOD1: buildings as solids, roads, land use, plant cover, water, walls and bridges as",
        "  triangulated surfaces lifted to heights (a 2.5D terrain with vertical stitch walls).",
        f"- Source holders (`bronhouder`): {', '.join(sources)} (G0503 = Gemeente Delft,",
        "  P0028 = Provincie Zuid-Holland, W0372 = Hoogheemraadschap van Delfland).",
        f"- Reference system: `{meta.get('referenceSystem', 'unknown')}` ({crs}, RD New + NAP height).",
        f"- Geographical extent (metadata): {extent}.",
        f"- Licence in the file's metadata: {lic_meta if lic_meta else 'none given (the metadata holds only the extent and the reference system)'}.",
        "- The BGT is Dutch open government data published through PDOK; the national catalogue",
        "  (data.overheid.nl) lists the BGT under CC BY 4.0 (earlier PDOK releases: CC0). Treat",
        "  this zone's geometry as CC BY 4.0 and credit: \"Bron: Basisregistratie Grootschalige",
        "  Topografie (BGT), Gemeente Delft / Provincie Zuid-Holland / Hoogheemraadschap van Delfland, via cjio (TU Delft)\".",
        "- cjio itself (the code that loaded and triangulated the file) is MIT licensed, copyright",
        "  (c) 2022 3D geoinformation group at TU Delft; its licence is copied here as",
        "  `LICENSE_cjio_code`.",
        "",
        "## Conversion",
        "",
        f"- Local frame (y-up metres): x = easting - {origin[0]:g}, y = height - {origin[2]:g},",
        f"  z = -(northing - {origin[1]:g}); origin = footprint centre at the median road height,",
        "  recorded in zone.toml [datum]. The map is a rotation (determinant +1), so the CityJSON",
        "  winding (counter-clockwise seen from outside) is preserved; roof normals point up.",
        f"- Buildings: {stats['buildings']} LOD1 solids, open at the bottom in the source, closed with",
        f"  a floor ({stats['buildings_closed']} closed afterwards, {stats['buildings_flipped']} flipped).",
        f"- Terrain: {stats['terrain_flipped']} downward-facing triangles flipped up, "
        f"{stats['dropped_duplicate']} duplicates and {stats['dropped_degenerate']} degenerate triangles dropped.",
        "  The sheet is consistently wound: on edges shared by two triangles only 10 of ~30,700",
        "  triangles disagree with a neighbour (non-manifold junctions at bridges excepted).",
        "- A single up-facing ground plane lies just below the lowest terrain point; the terrain",
        f"  sheet's open edges are closed with {stats['skirt_triangles']} outward-facing skirt triangles down to it.",
        "",
    ]
    _write_bytes(zdir / "README.md", "\n".join(lines).encode("utf-8"))
    lic = src.parent / "LICENSE_cjio_code"
    if lic.is_file():
        _write_bytes(zdir / "LICENSE_cjio_code", lic.read_bytes())


# =========================================================================== entry point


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
