"""The runtime sampler: world position -> (u, v, lod) -> one trilinear fetch (docs/texture-format.md).

This is the one definition of the mapping, shared by the engine code in ``engine/``
(``bakefarm_sampler.h``, ``.hlsl``, ``.glsl``), which the tests hold to it:

- u = (x - x0) / (x1 - x0), v = (z - z0) / (z1 - z0); row 0 of every level is z0, column 0 x0.
- lod, piecewise linear in y: for h_k <= y <= h_{k+1}, lod = k + (y - h_k) / (h_{k+1} - h_k);
  clamped to [0, N-1] (below h_0 -> 0, above h_{N-1} -> N-1).
- trilinear: lerp between level floor(lod) and floor(lod) + 1 (never past N-1) by the fraction;
  bilinear within each level with texel centres at (i + 0.5) / size; clamp to edge at the borders.

Vectorised numpy in float64.  A texture without the ``bakefarm:description`` metadata is refused.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .texture import TextureError, read_texture_levels

__all__ = ["ZoneTexture", "lod_from_height", "bilinear", "load_points"]


def lod_from_height(y, heights: Sequence[float]) -> np.ndarray:
    """Piecewise-linear lod of heights ``y`` for level heights ``heights``, in [0, N-1]."""
    h = np.asarray(heights, np.float64)
    y = np.asarray(y, np.float64)
    n = h.size
    if n == 0:
        raise ValueError("no level heights")
    if n == 1:
        return np.zeros_like(y)
    yc = np.clip(y, h[0], h[-1])
    k = np.clip(np.searchsorted(h, yc, side="right") - 1, 0, n - 2)
    lod = k + (yc - h[k]) / (h[k + 1] - h[k])
    return np.clip(lod, 0.0, n - 1.0)


def bilinear(level: np.ndarray, u, v) -> np.ndarray:
    """Bilinear lookup of one level (s, s, C) at (u, v), clamp to edge: (M, C)."""
    s_v, s_u = level.shape[0], level.shape[1]
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    fx = u * s_u - 0.5
    fy = v * s_v - 0.5
    x0 = np.floor(fx)
    y0 = np.floor(fy)
    tx = (fx - x0)[..., None]
    ty = (fy - y0)[..., None]
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    xa = np.clip(x0, 0, s_u - 1)
    xb = np.clip(x0 + 1, 0, s_u - 1)
    ya = np.clip(y0, 0, s_v - 1)
    yb = np.clip(y0 + 1, 0, s_v - 1)
    L = level.astype(np.float64, copy=False)
    top = L[ya, xa] * (1.0 - tx) + L[ya, xb] * tx
    bot = L[yb, xa] * (1.0 - tx) + L[yb, xb] * tx
    return top * (1.0 - ty) + bot * ty


@dataclass
class ZoneTexture:
    """A mip-packed zone texture: ``levels[k]`` (s_k, s_k, C) for k < N, and its description."""

    levels: list[np.ndarray]
    description: dict[str, Any]
    channels: list[str]
    path: Path | None = None

    @classmethod
    def open(cls, path: Path | str) -> ZoneTexture:
        path = Path(path)
        d = None
        try:
            from .texture import read_description

            d = read_description(path)
        except TextureError:
            raise
        n = int(d.get("num_levels") or 0)
        if n < 1:
            raise TextureError(f"{path}: bakefarm:description has no level count")
        if d.get("product") != "height" and len(d.get("levels") or []) != n:
            raise TextureError(f"{path}: bakefarm:description lists {len(d.get('levels') or [])} level "
                               f"heights for {n} levels")
        levels, d, names = read_texture_levels(path, levels=n)
        if len(levels) < n:
            raise TextureError(f"{path}: has {len(levels)} mip levels, the description says {n}")
        return cls([lv.astype(np.float32) for lv in levels], d, names, path)

    @property
    def num_levels(self) -> int:
        return len(self.levels)

    @property
    def heights(self) -> list[float]:
        h = self.description.get("levels") or []
        return [float(x) for x in h] if h else [0.0]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        b = self.description["bounds"]
        return float(b["x0"]), float(b["z0"]), float(b["x1"]), float(b["z1"])

    def uv(self, x, z) -> tuple[np.ndarray, np.ndarray]:
        x0, z0, x1, z1 = self.bounds
        return ((np.asarray(x, np.float64) - x0) / (x1 - x0),
                (np.asarray(z, np.float64) - z0) / (z1 - z0))

    def lod(self, y) -> np.ndarray:
        if self.num_levels == 1:
            return np.zeros_like(np.asarray(y, np.float64))
        return lod_from_height(y, self.heights)

    def sample_uvl(self, u, v, lod) -> np.ndarray:
        """Trilinear lookup at (u, v, lod): (M, C)."""
        u = np.atleast_1d(np.asarray(u, np.float64))
        v = np.atleast_1d(np.asarray(v, np.float64))
        lod = np.clip(np.atleast_1d(np.asarray(lod, np.float64)), 0.0, self.num_levels - 1.0)
        n = self.num_levels
        l0 = np.minimum(np.floor(lod).astype(np.int64), n - 1)
        l1 = np.minimum(l0 + 1, n - 1)
        f = (lod - l0)[:, None]
        out = np.zeros((u.size, self.levels[0].shape[2]), np.float64)
        for k in range(n):
            a = l0 == k
            if a.any():
                out[a] += (1.0 - f[a]) * bilinear(self.levels[k], u[a], v[a])
            b = (l1 == k) & (f[:, 0] > 0)
            if b.any():
                out[b] += f[b] * bilinear(self.levels[k], u[b], v[b])
        return out

    def sample(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Values (M, C) and lods (M,) at world positions ``points`` (M, 3) of (x, y, z)."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        u, v = self.uv(p[:, 0], p[:, 2])
        lod = self.lod(p[:, 1])
        return self.sample_uvl(u, v, lod), lod


def load_points(path: Path | str) -> np.ndarray:
    """Points from a text file: one ``x y z`` a line (spaces or commas; '#' starts a comment)."""
    path = Path(path)
    rows = []
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 3:
            raise ValueError(f"{path}:{n}: expected 3 numbers (x y z), got {len(parts)}")
        try:
            rows.append([float(x) for x in parts])
        except ValueError:
            raise ValueError(f"{path}:{n}: not a number in {line!r}") from None
    return np.asarray(rows, np.float64).reshape(-1, 3)
