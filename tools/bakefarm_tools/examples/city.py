"""The procedural city: blocks, streets, buildings, signs and lights on a layout grid (City)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .common import _BURY, _GROUND_MARGIN, SIGN_MATERIALS, _q
from .meshes import MeshBuilder, _write_bytes, _write_glb
from .tomlfiles import _write_lighting, _zone_toml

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
        for kx, kz in ((bx0 + 4, bz0 + 4), (bx1 - 7, bz1 - 6)):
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
