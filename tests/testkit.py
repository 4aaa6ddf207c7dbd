"""Helpers for the cross-component tests: glTF scenes, zones and job documents.

A module of its own (not conftest.py): tests/farm has its own conftest, and "conftest" as an
import name is ambiguous once both are collected.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pygltflib


def write_glb(path: Path, positions, indices, albedo=(0.5, 0.5, 0.5), emission=(0, 0, 0)) -> Path:
    """One mesh, one material, written with pygltflib (no normals: the baker uses face normals)."""
    positions = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
    indices = np.asarray(indices, dtype=np.uint32).reshape(-1)
    blob = positions.tobytes() + indices.tobytes()
    finite = positions[np.isfinite(positions).all(axis=1)]
    lo = finite.min(axis=0).tolist() if len(finite) else [0, 0, 0]
    hi = finite.max(axis=0).tolist() if len(finite) else [0, 0, 0]
    gltf = pygltflib.GLTF2(
        scene=0,
        scenes=[pygltflib.Scene(nodes=[0])],
        nodes=[pygltflib.Node(mesh=0)],
        meshes=[pygltflib.Mesh(primitives=[pygltflib.Primitive(
            attributes=pygltflib.Attributes(POSITION=0), indices=1, material=0)])],
        materials=[pygltflib.Material(
            pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(baseColorFactor=[*albedo, 1.0]),
            emissiveFactor=list(emission))],
        accessors=[
            pygltflib.Accessor(bufferView=0, componentType=pygltflib.FLOAT, count=len(positions),
                               type=pygltflib.VEC3, min=lo, max=hi),
            pygltflib.Accessor(bufferView=1, componentType=pygltflib.UNSIGNED_INT,
                               count=len(indices), type=pygltflib.SCALAR),
        ],
        bufferViews=[
            pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=positions.nbytes),
            pygltflib.BufferView(buffer=0, byteOffset=positions.nbytes, byteLength=indices.nbytes),
        ],
        buffers=[pygltflib.Buffer(byteLength=len(blob))],
    )
    gltf.set_binary_blob(blob)
    gltf.save_binary(str(path))
    return path


def box(lo, hi):
    """Closed box with outward counter-clockwise faces: (positions, indices)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    p = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0),
         (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    i = [0, 3, 2, 0, 2, 1, 4, 5, 6, 4, 6, 7, 0, 4, 7, 0, 7, 3,
         1, 2, 6, 1, 6, 5, 0, 1, 5, 0, 5, 4, 3, 7, 6, 3, 6, 2]
    return p, i


def ground(half, y=0.0):
    return [(-half, y, -half), (half, y, -half), (half, y, half), (-half, y, half)], [0, 2, 1, 0, 3, 2]


def job_document(geometry: list[Path], product="irradiance", level=0, tile=None, resolution=16,
                 levels=(1.0, 4.0), samples=8, lighting=None) -> dict:
    size = resolution >> level
    return {
        "schema": "bakefarm.job/1",
        "job_id": f"test-{product}-L{level}",
        "zone": {"name": "test", "bounds": {"x0": -8.0, "z0": -8.0, "x1": 8.0, "z1": 8.0},
                 "resolution": resolution, "levels": list(levels),
                 "geometry": [{"path": str(g)} for g in geometry]},
        "lighting": lighting or {"sun": {"direction": [0.3, 0.8, -0.5], "irradiance": [800, 800, 800]},
                                 "sky": {"type": "constant", "radiance": [0.5, 0.6, 0.9]}},
        "product": product,
        "level": level,
        "tile": tile or {"x": 0, "y": 0, "width": size, "height": size},
        "samples": samples,
        "seed": 1,
    }


def run_worker(worker: Path, job: dict, tmp: Path, name="job") -> subprocess.CompletedProcess:
    job_path = tmp / f"{name}.json"
    job_path.write_text(json.dumps(job))
    return subprocess.run([str(worker), "bake", "--job", str(job_path), "--out", str(tmp / f"{name}.exr")],
                          capture_output=True, text=True, timeout=120)


def write_zone(root: Path, meshes: dict[str, tuple], *, resolution=32, levels=(1.0, 4.0, 9.0),
               samples=8, tile_size=32, half=16.0, lighting: str | None = None) -> Path:
    """A zone folder: one glb per entry of `meshes` (name -> (positions, indices[, albedo])),
    and a `noon` lighting file."""
    (root / "geometry").mkdir(parents=True, exist_ok=True)
    (root / "lighting").mkdir(exist_ok=True)
    names = []
    for name, mesh in meshes.items():
        write_glb(root / "geometry" / f"{name}.glb", *mesh)
        names.append(f"geometry/{name}.glb")
    (root / "zone.toml").write_text(f"""\
resolution = {resolution}
levels = {list(levels)}
geometry = {json.dumps(names)}

[bounds]
x0 = {-half}
z0 = {-half}
x1 = {half}
z1 = {half}

[bake]
seed = 3
ao_radius = 6.0
tile_size = {tile_size}

[quality.preview]
samples = {samples}
[quality.final]
samples = {samples * 4}
""")
    (root / "lighting" / "noon.toml").write_text(lighting or """\
[sun]
azimuth = 135.0
elevation = 40.0
irradiance = 900.0
angular_radius = 0.27

[sky]
type = "gradient"
zenith = [0.25, 0.45, 0.9]
horizon = [0.7, 0.8, 0.95]
ground = [0.1, 0.1, 0.1]
""")
    return root


def merge(*meshes):
    """One (positions, indices) from several."""
    positions, indices = [], []
    for p, i in meshes:
        indices += [k + len(positions) for k in i]
        positions += list(p)
    return positions, indices
