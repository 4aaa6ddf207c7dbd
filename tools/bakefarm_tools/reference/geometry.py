"""A zone's geometry for the Mitsuba reference: triangles per material, read by the core's one
reader (:mod:`bakefarm.mesh_reader`, pygltflib), as the baker models them.

Only what the baker models: triangle positions (node transforms applied, winding flipped under a
mirroring transform), per-material mean albedo (baseColorFactor; textures are not sampled here and
raise unless ``ignore_textures``) and emission (emissiveFactor times KHR_materials_emissive_strength),
albedo clamped to 0.999 like the baker; zero-area triangles dropped (the baker drops them too).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bakefarm.mesh_reader import ALBEDO_MAX, MeshReadError, TriangleGroup, read_gltf, read_obj

__all__ = ["ALBEDO_MAX", "TriangleGroup", "load_geometry", "load_gltf", "load_obj"]


def load_gltf(path: Path | str, ignore_textures: bool = False) -> list[TriangleGroup]:
    """Triangles per material; a malformed file raises ValueError naming it, a textured
    material NotImplementedError unless ``ignore_textures``."""
    groups = read_gltf(path)
    for g in groups:
        if g.textured and not ignore_textures:
            raise NotImplementedError(f"{path}: material {g.name!r} has textures (the reference reads factors only)")
    return groups


def load_obj(path: Path | str) -> list[TriangleGroup]:
    """OBJ with an MTL library (Kd, Ke); polygons fanned into triangles."""
    return read_obj(path)


def load_geometry(paths, ignore_textures: bool = False) -> list[TriangleGroup]:
    groups: list[TriangleGroup] = []
    for p in paths:
        p = Path(p)
        if p.suffix.lower() in (".glb", ".gltf"):
            groups += load_gltf(p, ignore_textures)
        elif p.suffix.lower() == ".obj":
            groups += load_obj(p)
        else:
            raise MeshReadError(p, "unsupported geometry format")
    # Zero-area triangles have no normal (the baker drops them too).
    for g in groups:
        t = g.triangles
        area2 = np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
        g.triangles = t[area2 > 1e-12]
    return [g for g in groups if len(g.triangles)]
