"""Level placement that fits the scene: ``levels = "auto"`` and ``resolution = "auto"``.

The N slice heights are picked from the geometry alone (no bake, numpy only, deterministic):

1. **Height field.**  The zone's triangles (glTF 2.0 with node transforms, or OBJ) are split
   until every edge is shorter than half a cell of a G x G grid over the bounds (G = 128, or R
   for smaller textures), and the highest sample per cell gives H(x, z), the top of the
   geometry (3 m cells over the example zones, so streets stay open).  The ground is the 10th
   percentile of H, the tallest structure its maximum.
2. **The ground layer.**  Levels 0, 1, 2 sit 1, 3 and 6 m above the ground.  Near the ground
   the light changes fastest with height (the patch of ground a point sees grows with its
   height, so the field is scale-free there and wants geometric spacing) and on scales finer
   than any proxy grid resolves; level 0 at 1 m is where engines look up most.
3. **A proxy of the light field** at M = 32 candidate heights above the ground layer (denser
   low down) up to the top of the volume the texture serves, ground + max(120 m, 1.25 x
   tallest), under four representative suns (45 degrees up, one per quadrant): sky radiance 1
   where the upper hemisphere is open (horizon angles over H in 8 azimuths), walls where it is
   blocked (FLOOR in shade, brighter when they face the sun and the point itself is sunlit, as
   in a street canyon above its shadow line), and below, the solid-angle (Poisson kernel)
   average of the surfaces' radiance (lit or shaded by the same suns on H).  Points below H are
   inside geometry and do not count.
4. **The texture's own reconstruction of the proxy.**  A candidate height used as level k
   holds the proxy area-averaged over free space to R / 2^k texels (filled inside solids like
   the baker's fill), read back bilinearly; between two levels the lookup is linear in y, as
   the runtime sampler does.
5. **Dynamic programming** over the candidates picks levels 3..N-1 to minimise the squared
   relative reconstruction error of the proxy, integrated uniformly in y over the free volume
   and summed over the suns: a segment between level k at c_i and level k+1 at c_j costs a
   closed form in inner products of the level images (a few matrix products), so the optimum
   over all schedules is exact for the proxy.

Because level k has R / 2^k texels a side, the optimum balances vertical spacing against
horizontal detail: it keeps the fine levels where the buildings are, and lifts the coarse ones
to where the field is smooth enough for their texels.  Measured against the fixed and uniform
schedules with real bakes by ``python -m bakefarm_tools.placement_study`` (docs/results.md).

``auto_resolution`` picks R = 2^round(log2(extent / 1 m)), clamped to 32..1024.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "DEFAULT_LEVEL_COUNT",
    "Geometry",
    "read_triangles",
    "height_field",
    "auto_resolution",
    "auto_levels",
    "PlacementModel",
]

DEFAULT_LEVEL_COUNT = 9
GRID = 128  # height field and proxy (3 m cells over a 384 m zone: streets stay open)
DP_GRID = 64  # the dynamic programme's grid (enough for the levels it places, k >= 3)
CANDIDATES = 32
MIN_TOP = 120.0  # metres above ground: the volume the texture serves reaches at least this high
TEXEL_TARGET = 1.0  # metres per level-0 texel for resolution = "auto"
FLOOR = 0.2  # radiance of a surface in shade (sky light it reflects), sky radiance = 1
SUN_STRENGTH = 2.0  # radiance of a surface facing a sun at normal incidence, sky radiance = 1
SUN_ELEVATION = 45.0  # degrees: representative suns, one per quadrant of azimuth
SUN_AZIMUTHS = (45.0, 135.0, 225.0, 315.0)
# The ground layer: levels 0, 1, 2 at these heights above the ground.  Near the ground the light
# changes fastest with height (the patch of ground a point sees grows with its height, so the
# field is scale-free there and wants geometric spacing) and on scales finer than the proxy
# grid resolves, so these are not left to the proxy.  Level 0 at 1 m is where engines look up
# most (characters, decals, ground particles).
GROUND_LEVELS = (1.0, 3.0, 6.0)
_AZIMUTHS = 8
MAX_SPLIT_TRIANGLES = 1 << 21  # bounds the height field's work and memory (~150 MB) on any input


# --------------------------------------------------------------------------- geometry


@dataclass
class Geometry:
    triangles: np.ndarray  # (T, 3, 3) float64 world positions


def read_triangles(paths: Iterable[Path | str]) -> Geometry:
    """Every triangle of the files (:mod:`bakefarm.mesh_reader`: glTF 2.0 / GLB with node
    transforms, OBJ), finite only.  A file that cannot be read raises AssetError naming it
    (field "geometry")."""
    from .mesh_reader import read_geometry
    from .zones import AssetError

    parts: list[np.ndarray] = []
    for p in paths:
        p = Path(p)
        try:
            parts += [g.triangles for g in read_geometry([p])]
        except (ValueError, MemoryError, OSError) as e:  # MeshReadError names the element or line
            why = getattr(e, "detail", None) or f"{type(e).__name__}: {e}"
            raise AssetError(p, "geometry", f'cannot be read for levels = "auto" ({why})') from None
    tris = np.concatenate(parts) if parts else np.zeros((0, 3, 3))
    tris = tris[np.isfinite(tris).all(axis=(1, 2))]
    return Geometry(tris)


def height_field(geom: Geometry, bounds: Sequence[float], grid: int = GRID) -> np.ndarray:
    """Highest geometry per cell of a grid x grid raster over bounds (x0, z0, x1, z1); row 0 at
    z0.  -inf where nothing is above the cell."""
    x0, z0, x1, z1 = (float(b) for b in bounds)
    cx, cz = (x1 - x0) / grid, (z1 - z0) / grid
    lim = 0.5 * min(cx, cz)
    H = np.full(grid * grid, -np.inf)

    def meeting_bounds(t: np.ndarray) -> np.ndarray:
        """The triangles whose xz bounding box meets the bounds."""
        lo, hi = t.min(axis=1), t.max(axis=1)
        return t[(hi[:, 0] >= x0) & (lo[:, 0] <= x1) & (hi[:, 2] >= z0) & (lo[:, 2] <= z1)]

    t = meeting_bounds(geom.triangles)

    def deposit(pts: np.ndarray) -> None:
        # cells in floating point, cast only inside the grid: a vertex at 1e38 or NaN lands nowhere
        fx = np.floor((pts[:, 0] - x0) / cx)
        fz = np.floor((pts[:, 2] - z0) / cz)
        ok = (fx >= 0) & (fx < grid) & (fz >= 0) & (fz < grid) & np.isfinite(pts[:, 1])
        np.maximum.at(H, fz[ok].astype(np.int64) * grid + fx[ok].astype(np.int64), pts[ok, 1])

    for _ in range(40):  # split the longest edge (in xz) until every edge is short
        if not len(t):
            break
        e = np.stack([t[:, 1] - t[:, 0], t[:, 2] - t[:, 1], t[:, 0] - t[:, 2]], axis=1)
        exz = np.hypot(e[..., 0], e[..., 2])
        longest = exz.argmax(axis=1)
        done = exz.max(axis=1) <= lim
        fin = t[done]
        deposit(fin.reshape(-1, 3))
        deposit(fin.mean(axis=1))
        deposit(0.5 * (fin + np.roll(fin, -1, axis=1)).reshape(-1, 3))
        t, longest = t[~done], longest[~done]
        if not len(t):
            break
        a = t[np.arange(len(t)), longest]
        b = t[np.arange(len(t)), (longest + 1) % 3]
        c = t[np.arange(len(t)), (longest + 2) % 3]
        mid = 0.5 * (a + b)
        # Halves outside the bounds are dropped at once: a ground plane far larger than the zone
        # would otherwise double 40 times (2^40 triangles, fuzz/corpus/gltf_python).
        t = meeting_bounds(np.concatenate([np.stack([a, mid, c], axis=1), np.stack([mid, b, c], axis=1)]))
        if len(t) > MAX_SPLIT_TRIANGLES:  # slivers: stop refining; their corners still count
            break
    if len(t):
        deposit(t.reshape(-1, 3))
    return H.reshape(grid, grid)


def auto_resolution(bounds: Sequence[float]) -> int:
    """2^round(log2(extent / 1 m)), clamped to 32..1024."""
    x0, z0, x1, z1 = (float(b) for b in bounds)
    extent = max(x1 - x0, z1 - z0)
    r = 2 ** int(round(math.log2(max(extent / TEXEL_TARGET, 1.0))))
    return int(min(max(r, 32), 1024))


# --------------------------------------------------------------------------- the proxy


def _box_mean(v: np.ndarray, w: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
    """Free-space-weighted f x f box means of v (M, G, G) with weights w; (values, weight)."""
    M, G, _ = v.shape
    s = G // f
    ws = w.reshape(M, s, f, s, f).sum(axis=(2, 4))
    vs = (v * w).reshape(M, s, f, s, f).sum(axis=(2, 4))
    return np.where(ws > 0, vs / np.maximum(ws, 1e-12), np.nan), ws / (f * f)


def _fill_nan(v: np.ndarray) -> np.ndarray:
    """Fill NaN cells of (M, s, s) from 8-neighbours, pass by pass (like the baker's fill)."""
    out = v.copy()
    for m in range(out.shape[0]):
        a = out[m]
        if not np.isnan(a).any():
            continue
        if np.isnan(a).all():
            a[:] = 0.0
            continue
        for _ in range(a.shape[0] * 2):
            bad = np.isnan(a)
            if not bad.any():
                break
            pad = np.pad(a, 1, constant_values=np.nan)
            acc = np.zeros_like(a)
            cnt = np.zeros_like(a)
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    if dy == dx == 0:
                        continue
                    nb = pad[1 + dy:1 + dy + a.shape[0], 1 + dx:1 + dx + a.shape[1]]
                    ok = ~np.isnan(nb)
                    acc += np.where(ok, nb, 0.0)
                    cnt += ok
            a[bad & (cnt > 0)] = acc[bad & (cnt > 0)] / cnt[bad & (cnt > 0)]
        out[m] = a
    return out


def _upsample(v: np.ndarray, G: int) -> np.ndarray:
    """Bilinear read-back of (M, s, s) levels at the centres of a G x G grid (clamp to edge)."""
    M, s, _ = v.shape
    if s == G:
        return v
    c = (np.arange(G) + 0.5) / G * s - 0.5
    i0 = np.floor(c).astype(int)
    t = c - i0
    a, b = np.clip(i0, 0, s - 1), np.clip(i0 + 1, 0, s - 1)
    rows = v[:, a, :] * (1 - t)[None, :, None] + v[:, b, :] * t[None, :, None]
    return rows[:, :, a] * (1 - t)[None, None, :] + rows[:, :, b] * t[None, None, :]


class PlacementModel:
    """The proxy field of a zone and the dynamic programme over level schedules."""

    def __init__(self, H: np.ndarray, bounds: Sequence[float], resolution: int,
                 candidates: int = CANDIDATES, top: float | None = None):
        self.bounds = tuple(float(b) for b in bounds)
        G = H.shape[0]
        self.G = G
        self.resolution = int(resolution)
        finite = H[np.isfinite(H)]
        self.ground = float(np.percentile(finite, 10)) if finite.size else 0.0
        self.tallest = float(finite.max()) if finite.size else self.ground
        self.H = np.where(np.isfinite(H), H, self.ground - 1.0)
        span = max(MIN_TOP, 1.25 * (self.tallest - self.ground))
        self.top = self.ground + span if top is None else float(top)
        # candidate heights: the ground layer GROUND_LEVELS (levels 0.. there, see solve), then
        # denser near the ground than high up
        base = [self.ground + h for h in GROUND_LEVELS]
        lo = base[-1] if base else self.ground + 0.25
        rest = candidates - len(base)
        j = np.arange(1, rest + 1) / rest
        self.c = np.concatenate([np.array(base), lo + (self.top - lo) * j ** 2])
        self.fixed_prefix = len(base)
        # weights of a uniform-in-y integral over [ground, top] (trapezoid on the candidates)
        edges = np.concatenate([[self.ground], 0.5 * (self.c[1:] + self.c[:-1]), [self.top]])
        self.omega = np.diff(edges)
        P, free = self._proxy()
        # the dynamic programme runs on a coarser grid: free-space means of the proxy
        # (the levels it places, k >= 3, have at most R / 8 texels a side)
        f = max(1, G // min(DP_GRID, max(16, self.resolution // 8)))
        g = G // f
        M, S = P.shape[:2]
        fw = free.reshape(M, 1, g, f, g, f).sum(axis=(3, 5))
        ps = (P * free).reshape(M, S, g, f, g, f).sum(axis=(3, 5))
        self.P = np.where(fw > 0, ps / np.maximum(fw, 1e-12), 1.0)
        self.free = fw / (f * f)
        self.G = g
        self.H = self.H.reshape(g, f, g, f).max(axis=(1, 3))

    # -- proxy ---------------------------------------------------------------------------
    def _slopes(self, ys: np.ndarray, Hs: np.ndarray, cell: float, azimuths: Sequence[float]) -> np.ndarray:
        """tan of the horizon elevation (>= 0) seen from heights ys ((M, G, G) or (M,)) over the
        height field Hs in each azimuth (radians from +x towards +z): (A, M, G, G).  Outside
        the bounds the ground is open."""
        G = Hs.shape[0]
        ys = np.asarray(ys, np.float64)
        if ys.ndim == 1:
            ys = np.broadcast_to(ys[:, None, None], (ys.size, G, G))
        steps = []
        d = cell
        while d < G * cell:
            steps.append(d)
            d *= 1.6
        iy, ix = np.mgrid[0:G, 0:G]
        out = np.zeros((len(azimuths),) + ys.shape)
        for a, ang in enumerate(azimuths):
            dx, dz = math.cos(ang), math.sin(ang)
            best = out[a]
            for d in steps:
                jx = np.floor(ix + 0.5 + dx * d / cell).astype(int)
                jz = np.floor(iy + 0.5 + dz * d / cell).astype(int)
                inside = (jx >= 0) & (jx < G) & (jz >= 0) & (jz < G)
                h = np.where(inside, Hs[np.clip(jz, 0, G - 1), np.clip(jx, 0, G - 1)], self.ground)
                np.maximum(best, (h[None] - ys) / d, out=best)
        return out

    def _proxy(self) -> tuple[np.ndarray, np.ndarray]:
        """P (M, S, G, G): the proxy field under S representative suns; free (M, 1, G, G)."""
        G = self.G
        x0, z0, x1, z1 = self.bounds
        cell = max((x1 - x0), (z1 - z0)) / G
        ys = self.c
        az = [2 * math.pi * a / _AZIMUTHS for a in range(_AZIMUTHS)]
        tan_a = self._slopes(ys, self.H, cell, az)  # (A, M, G, G)
        sin_a = tan_a / np.sqrt(1.0 + tan_a * tan_a)  # blocked share of each azimuth's upper band
        el = math.radians(SUN_ELEVATION)
        S = len(SUN_AZIMUTHS)
        P = np.zeros((len(ys), S, G, G))
        # surfaces lit by each sun: the horizon towards the sun is below it
        sun_az = [math.radians(a) for a in SUN_AZIMUTHS]
        lit = (self._slopes((self.H + 0.1)[None], self.H, cell, sun_az)[:, 0] < math.tan(el)).astype(float)
        ground_rad = FLOOR + SUN_STRENGTH * math.sin(el) * lit  # (S, G, G) radiance of the top surfaces
        # is the point itself in the sun?  In a street canyon the walls around a point are lit
        # above the shadow line and dark below it, like the point
        sunny = (self._slopes(ys, self.H, cell, sun_az) < math.tan(el)).astype(float)  # (S, M, G, G)
        for si, phi in enumerate(sun_az):
            # upper hemisphere: sky (1) where open, walls where blocked; a wall seen in azimuth a
            # faces a + pi, lit when it faces the sun and the canyon is sunlit at that height
            up = np.zeros((len(ys), G, G))
            for a, ang in enumerate(az):
                facing = SUN_STRENGTH * math.cos(el) * max(0.0, math.cos(ang + math.pi - phi))
                up += (1.0 - sin_a[a]) + sin_a[a] * (FLOOR + facing * sunny[si])
            P[:, si] = up / _AZIMUTHS
        # lower hemisphere: the solid-angle (Poisson kernel) average of the surfaces below, on a
        # grid of at most 64 cells (it is a blur), repeated back to the proxy grid
        r = 6
        fd = max(1, G // 64)
        Gd = G // fd
        Hd = self.H.reshape(Gd, fd, Gd, fd).max(axis=(1, 3))
        ground_rad = ground_rad.reshape(S, Gd, fd, Gd, fd).mean(axis=(2, 4))
        celld = cell * fd
        offs = [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)]
        for m, y in enumerate(ys):
            f = 1  # coarser grids as the height above the ground grows (the kernel widens)
            while f < Gd // 4 and celld * f * 2 <= (y - self.ground) / 2.0:
                f *= 2
            s = Gd // f
            Hc = Hd.reshape(s, f, s, f).max(axis=(1, 3))
            Rc = ground_rad.reshape(S, s, f, s, f).mean(axis=(2, 4))
            def pad(a):
                return np.pad(a, [(0, 0)] * (a.ndim - 2) + [(r, r), (r, r)], mode="edge")

            Rp, dp, bp = pad(Rc), pad(np.maximum(y - Hc, 0.5)), pad((y > Hc).astype(float))
            acc = np.zeros((S, s, s))
            wsum = np.zeros((s, s))
            for dy, dx in offs:
                rr = (dx * dx + dy * dy) * (celld * f) ** 2
                sl = (slice(r + dy, r + dy + s), slice(r + dx, r + dx + s))
                d = dp[sl]
                k = bp[sl] * d / (rr + d * d) ** 1.5
                acc += k * Rp[(slice(None),) + sl]
                wsum += k
            down = np.where(wsum > 0, acc / np.maximum(wsum, 1e-30), FLOOR)
            P[m] += np.repeat(np.repeat(down, f * fd, axis=1), f * fd, axis=2)
        free = (ys[:, None, None] > self.H[None]).astype(float)[:, None]
        return P, free

    # -- reconstruction and DP -----------------------------------------------------------
    def level_images(self, k: int) -> np.ndarray:
        """The proxy at every candidate height as level k would hold it, read back on the grid:
        (M, S * G * G)."""
        G = self.G
        M, S = self.P.shape[:2]
        size = max(1, self.resolution >> k)
        f = max(1, G // size)
        P = self.P.reshape(M * S, G, G)
        free = np.broadcast_to(self.free, self.P.shape).reshape(M * S, G, G)
        vals, _ = _box_mean(P, free, f)
        return _upsample(_fill_nan(vals), G).reshape(M, -1)

    def solve(self, n: int) -> list[float]:
        M = len(self.c)
        n = max(1, min(n, M))
        free = np.broadcast_to(self.free, self.P.shape)
        W = (free / self.P ** 2).reshape(M, -1)  # squared relative error, free space only
        Pf = self.P.reshape(M, -1)
        Q = (W * Pf * Pf).sum(axis=1)
        L = [self.level_images(k) for k in range(n)]
        X = np.stack([(W * Pf) @ Lk.T for Lk in L])  # X[k, m, i] = <w_m, P_m L_{k,i}>
        Y = np.stack([W @ (Lk * Lk).T for Lk in L])  # Y[k, m, i] = <w_m, L_{k,i}^2>
        # E_k(m, i): error at height m if level k at c_i is used alone (clamped lookups)
        E = Q[None, :, None] - 2 * X + Y
        c, om = self.c, self.omega
        below = np.array([[om[:i + 1] @ E[0, :i + 1, i] for i in range(M)]])[0]
        npre = min(self.fixed_prefix, n)
        if npre:
            below[1:] = np.inf  # level 0 is the first ground-layer height
        best = below.copy()
        back: list[np.ndarray] = []
        for k in range(1, n):
            # segment cost between level k-1 at c_i and level k at c_j, heights in (c_i, c_j]
            # Z[m, i, j] = <w_m, L_{k-1,i} L_{k,j}>, only for the i level k-1 may take
            rows = np.flatnonzero(np.isfinite(best))
            Z = np.zeros((M, M, M))
            W32, A32, B32 = W.astype(np.float32), L[k - 1][rows].astype(np.float32), L[k].T.astype(np.float32)
            Z[:, rows, :] = (W32[:, None, :] * A32[None]) @ B32
            seg = np.full((M, M), np.inf)
            for i in rows:
                if i >= M - 1:
                    continue
                js = np.arange(i + 1, M)
                tot = np.zeros(js.size)
                for m in range(i + 1, M):
                    sel = js >= m
                    if not sel.any():
                        break
                    j = js[sel]
                    with np.errstate(divide="ignore", invalid="ignore"):  # undefined t: see below
                        t = (c[m] - c[i]) / (c[j] - c[i])
                    e = (Q[m] - 2 * (1 - t) * X[k - 1, m, i] - 2 * t * X[k, m, j]
                         + (1 - t) ** 2 * Y[k - 1, m, i] + t * t * Y[k, m, j] + 2 * t * (1 - t) * Z[m, i, j])
                    tot[sel] += om[m] * e
                # a segment whose cost is undefined (heights too close or too far apart for
                # float64: a vertex at 1e38) is never chosen; a NaN would win every argmin below
                seg[i, js] = np.where(np.isfinite(tot), tot, np.inf)
            cand = best[:, None] + seg
            back.append(cand.argmin(axis=0))
            best = cand.min(axis=0)
            if k < npre:  # the ground layer: level k sits at the k-th ground-layer height
                keep = best[k]
                best[:] = np.inf
                best[k] = keep
        above = np.array([om[i + 1:] @ E[n - 1, i + 1:, i] for i in range(M)])
        total = best + above
        j = int(np.argmin(total))
        chosen = [j]
        for bk in reversed(back):
            j = int(bk[j])
            chosen.append(j)
        chosen.reverse()
        self.predicted_error = float(total.min())
        return [float(c[i]) for i in chosen]


def auto_levels(geometry_files: Iterable[Path | str], bounds: Sequence[float], resolution: int,
                n: int = DEFAULT_LEVEL_COUNT) -> tuple[float, ...]:
    """N level heights (metres, strictly increasing, rounded to 0.1 m) fitted to the geometry."""
    n = max(1, min(int(n), int(resolution).bit_length()))
    geom = read_triangles(geometry_files)
    H = height_field(geom, bounds, min(GRID, max(16, int(resolution))))
    if not np.isfinite(H).any():  # no geometry: the light field does not change with height
        return tuple(float(x) for x in np.round(np.linspace(1.0, MIN_TOP, n), 1)) if n > 1 else (1.0,)
    model = PlacementModel(H, bounds, resolution)
    hs = model.solve(n)
    out: list[float] = []
    for h in hs:
        h = round(h, 1)
        if out and h <= out[-1]:
            h = round(out[-1] + 0.1, 1)
        out.append(h)
    return tuple(out)


_CACHE: dict[tuple, tuple[float, ...]] = {}


def auto_levels_cached(geometry: tuple[tuple[Path, str], ...], bounds: Sequence[float], resolution: int,
                       n: int) -> tuple[float, ...]:
    """:func:`auto_levels`, remembered per (geometry content hashes, bounds, resolution, n)."""
    key = (tuple(sha for _, sha in geometry), tuple(float(b) for b in bounds), int(resolution), int(n))
    if key not in _CACHE:
        _CACHE[key] = auto_levels([p for p, _ in geometry], bounds, resolution, n)
    return _CACHE[key]
