"""Test helpers: build tiny valid zones, tile EXRs and a fake bakefarm-worker."""

from __future__ import annotations

import json
import stat
import struct
import sys
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

ZONE_TOML = """\
resolution = 32
levels = [1.0, 3.0, 6.0]
geometry = ["geometry/ground.glb"]

[bounds]
x0 = -16.0
z0 = -16.0
x1 = 16.0
z1 = 16.0

[datum]
crs = "EPSG:7415"
origin = [84600.0, 447000.0, 0.0]

[bake]
seed = 7
ao_radius = 5.0
max_bounces = 16
include_direct = false
min_valid_fraction = 0.05
tile_size = 16

[quality.preview]
samples = 4

[quality.final]
samples = 64
"""

NOON_TOML = """\
[sun]
azimuth = 135.0
elevation = 35.0
irradiance = 900.0
color = [1.0, 0.96, 0.9]
angular_radius = 0.27

[sky]
type = "gradient"
zenith = [0.25, 0.45, 0.9]
horizon = [0.7, 0.8, 0.95]
ground = [0.1, 0.1, 0.1]

[[point_lights]]
position = [10.0, 4.0, -3.0]
color = [1.0, 0.8, 0.6]
power = 200.0

[[spot_lights]]
position = [0.0, 6.0, 0.0]
direction = [0.0, -2.0, 0.0]
color = [1.0, 1.0, 1.0]
power = 500.0
outer_angle = 40.0
inner_angle = 30.0
"""

DUSK_TOML = """\
[sky]
type = "envmap"
path = "sky/dusk.exr"
scale = 2.0
rotation = 90.0
"""


def glb_bytes(positions=None, version: int = 2, asset_version: str = "2.0",
              magic: bytes = b"glTF", json_override: bytes | None = None) -> bytes:
    """A minimal binary glTF: one mesh of triangles (default: a 40 m ground quad at y=0)."""
    if positions is None:
        positions = [(-20, 0, -20), (-20, 0, 20), (20, 0, 20),  # counter-clockwise seen from +y
                     (-20, 0, -20), (20, 0, 20), (20, 0, -20)]
    pos = np.asarray(positions, np.float32)
    binary = pos.tobytes()
    doc = {
        "asset": {"version": asset_version},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1.0]}}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3",
                       "min": pos.min(axis=0).tolist(), "max": pos.max(axis=0).tolist()}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(binary)}],
        "buffers": [{"byteLength": len(binary)}],
    }
    js = json_override if json_override is not None else json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(binary), 0x004E4942) + binary
    return magic + struct.pack("<II", version, 12 + len(body)) + body


def write_exr(path: Path, pixels: np.ndarray, channels=("R", "G", "B")) -> None:
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], oiio.HALF)
    spec.channelnames = tuple(channels)
    spec.attribute("compression", "zip")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec), out.geterror()
    assert out.write_image(np.ascontiguousarray(pixels, np.float32))
    out.close()


def make_zone(base: Path, name: str = "harbour", zone_toml: str = ZONE_TOML) -> Path:
    """``base/zones/<name>`` with zone.toml, a ground quad, lighting noon + dusk, a sky map."""
    z = base / "zones" / name
    (z / "geometry").mkdir(parents=True)
    (z / "lighting").mkdir()
    (z / "sky").mkdir()
    (z / "zone.toml").write_text(zone_toml)
    (z / "geometry" / "ground.glb").write_bytes(glb_bytes())
    (z / "lighting" / "noon.toml").write_text(NOON_TOML)
    (z / "lighting" / "dusk.toml").write_text(DUSK_TOML)
    write_exr(z / "sky" / "dusk.exr", np.full((8, 16, 3), 0.5, np.float32))
    return z


# --------------------------------------------------------------------------- synthetic tiles

TILE_CHANNELS = {
    "irradiance": [("R", "half"), ("G", "half"), ("B", "half"), ("valid", "half"), ("n", "float"),
                   ("var.R", "float"), ("var.G", "float"), ("var.B", "float")],
    "ao": [("Y", "half"), ("valid", "half"), ("n", "float"), ("var.Y", "float")],
    "height": [("Y", "float"), ("valid", "half")],
}


def synthetic_level(product: str, level: int, size: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Deterministic full-level channel arrays, with holes of invalid texels."""
    y, x = np.mgrid[0:size, 0:size].astype(np.float64)
    rng = np.random.default_rng(seed * 1000 + level * 10 + len(product))
    noise = rng.random((size, size))
    valid = np.clip(noise * 1.2 - 0.1, 0.0, 1.0)
    valid[(x > size * 0.3) & (x < size * 0.45) & (y > size * 0.2) & (y < size * 0.7)] = 0.0  # a "building"
    base = 1.0 + 0.5 * np.sin(x * 0.3 + level) * np.cos(y * 0.2)
    chans: dict[str, np.ndarray] = {"valid": valid}
    if product == "irradiance":
        chans["R"] = base * 3.0
        chans["G"] = base * 2.0
        chans["B"] = base * 1.5
        for c in ("R", "G", "B"):
            chans[c] = np.where(valid > 0, chans[c], 0.0)
            chans["var." + c] = chans[c] * 0.1
        chans["n"] = np.round(valid * 16)
    elif product == "ao":
        chans["Y"] = np.where(valid > 0, np.clip(base * 0.5, 0, 1), 0.0)
        chans["var.Y"] = chans["Y"] * 0.05
        chans["n"] = np.round(valid * 16)
    else:
        chans["Y"] = np.where(valid > 0, 2.0 + 10 * noise, -10000.0)
    return {k: v.astype(np.float32) for k, v in chans.items()}


def write_tile_exr(path: Path, product: str, level: int, chans: dict[str, np.ndarray],
                   tile: dict, attrs: dict | None = None) -> None:
    """Write one tile result in the docs/job-format.md layout."""
    x, y, w, h = tile["x"], tile["y"], tile["width"], tile["height"]
    names = [c for c, _ in TILE_CHANNELS[product]]
    types = [oiio.HALF if t == "half" else oiio.FLOAT for _, t in TILE_CHANNELS[product]]
    data = np.stack([chans[c][y:y + h, x:x + w] for c in names], axis=2).astype(np.float32)
    spec = oiio.ImageSpec(w, h, len(names), oiio.FLOAT)
    spec.channelnames = tuple(names)
    spec.channelformats = tuple(oiio.TypeDesc(t) for t in types)
    spec.attribute("compression", "zip")
    spec.attribute("bakefarm:product", product)
    spec.attribute("bakefarm:level", level)
    for k, v in (attrs or {}).items():
        spec.attribute(k, v)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec), out.geterror()
    assert out.write_image(np.ascontiguousarray(data))
    out.close()


FAKE_WORKER = r'''
import json, os, sys
sys.path.insert(0, {tests_dir!r})
import zonekit
args = sys.argv[1:]
assert args[0] == "bake", args
jobs_path = args[args.index("--jobs") + 1]
out_dir = args[args.index("--out-dir") + 1]
if os.environ.get("FAKE_WORKER_FAIL"):
    sys.stderr.write("fake worker: something broke\nfake worker: boom at texel 3\n")
    sys.exit(int(os.environ["FAKE_WORKER_FAIL"]))
empty_level = int(os.environ.get("FAKE_EMPTY_LEVEL", "-1"))
jobs = [json.loads(l) for l in open(jobs_path) if l.strip()]
for job in jobs:
    size = job["zone"]["resolution"] >> job["level"]
    chans = zonekit.synthetic_level(job["product"], job["level"], size, job["seed"])
    if job["level"] == empty_level and job["product"] != "height":
        chans["valid"][:] = 0
    t = job["tile"]
    print("not json progress noise", flush=True)
    for r in range(0, t["height"], 4):
        print(json.dumps({{"event": "progress", "job_id": job["job_id"], "done": r, "total": t["height"]}}), flush=True)
    out = os.path.join(out_dir, job["job_id"] + ".exr")
    zonekit.write_tile_exr(out, job["product"], job["level"], chans, t,
                           {{"bakefarm:job_id": job["job_id"], "bakefarm:samples": job["samples"],
                            "bakefarm:seed": job["seed"], "bakefarm:baker_version": "fake-1"}})
    print(json.dumps({{"event": "done", "job_id": job["job_id"], "out": out, "seconds": 0.0, "rays": 0}}), flush=True)
'''


def make_fake_worker(dirpath: Path) -> Path:
    p = dirpath / "fake-bakefarm-worker"
    p.write_text(f"#!{sys.executable}\n" + FAKE_WORKER.format(tests_dir=str(Path(__file__).parent)))
    p.chmod(p.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return p
