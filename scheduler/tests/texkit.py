"""Test helpers for bakefarm.texture / bakefarm.sampler: synthetic slices of a zone + a manifest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import zonekit

from bakefarm.slices import LevelImage, slice_attributes, write_slice_exr
from bakefarm.zones import load_zone, sha256_file


def level_values(product: str, k: int, size: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic (values (s, s, C), valid (s, s)) with structure and invalid texels; values
    are exactly representable in half floats (the slices store halves)."""
    rng = np.random.default_rng(seed * 100 + k * 7 + len(product))
    y, x = np.mgrid[0:size, 0:size].astype(np.float64)
    base = 2.0 + np.sin(0.7 * x + k) * np.cos(0.45 * y) + 0.3 * rng.random((size, size))
    base[(x > size * 0.55) & (y < size * 0.4)] *= 4.0  # a sharp edge
    valid = np.clip(rng.random((size, size)) * 1.3 - 0.05, 0.0, 1.0)
    if product == "irradiance":
        v = np.stack([base * 30.0, base * 25.0 + k, base * 20.0 + 2 * k], axis=2)
    elif product == "ao":
        v = np.clip(base / 8.0, 0.0, 1.0)[:, :, None]
    else:
        v = (1.0 + 10.0 * rng.random((size, size)))[:, :, None]
        v[valid < 0.1] = -10000.0
        return v.astype(np.float32), valid.astype(np.float16).astype(np.float32)
    return (v.astype(np.float16).astype(np.float32), valid.astype(np.float16).astype(np.float32))


def make_bake_dir(tmp: Path, *, zone_toml: str = zonekit.ZONE_TOML, name: str = "harbour",
                  products=("irradiance", "ao", "height"), seed: int = 0) -> Path:
    """A folder laid out like a `bakefarm bake` output: slices/*.exr and manifest.json."""
    zdir = zonekit.make_zone(tmp / f"assets-{name}", name=name, zone_toml=zone_toml)
    zone = load_zone(zdir)
    out = tmp / f"bake-{name}"
    for product in products:
        n = 1 if product == "height" else zone.num_levels
        for k in range(n):
            s = zone.level_size(k)
            values, valid = level_values(product, k, s, seed)
            img = LevelImage(product, k, s, values, valid, {}, {}, filled=valid < 0.05)
            attrs = slice_attributes(zone, img, samples=4, seed=zone.bake.seed, baker_version="test-1",
                                     tod="noon" if product == "irradiance" else None,
                                     min_valid_fraction=zone.bake.min_valid_fraction)
            write_slice_exr(out / "slices" / f"{product}_L{k}.exr", img, attrs)
    inputs = {p.relative_to(zdir).as_posix(): sha256_file(p)
              for p in [zdir / "zone.toml", zdir / "geometry" / "ground.glb", zdir / "lighting" / "noon.toml"]}
    manifest = {
        "schema": "bakefarm.manifest/1",
        "zone": zone.name,
        "tod": "noon" if "irradiance" in products else None,
        "products": list(products),
        "quality": "preview",
        "resolution": zone.resolution,
        "bounds": zone.bounds.to_job(),
        "datum": {"crs": zone.datum.crs, "origin": list(zone.datum.origin)} if zone.datum else None,
        "levels": [float(h) for h in zone.levels],
        "samples": 4,
        "seed": zone.bake.seed,
        "settings": {"max_bounces": 16, "include_direct": False, "ao_radius": 5.0,
                     "min_valid_fraction": zone.bake.min_valid_fraction},
        "baker_version": "test-1",
        "inputs": inputs,
        "input_hash": {"geometry": "g" * 64, "lighting": "l" * 64, "all": "a" * 64},
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return out
