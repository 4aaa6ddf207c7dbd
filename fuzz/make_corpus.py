"""Write the committed seed corpora of the fuzz harnesses (docs/fuzzing.md).

    .venv/bin/python fuzz/make_corpus.py --worker build/baker-worker/bakefarm-worker

Seeds are small valid and near-valid inputs taken from the real producers: the zone.toml and
lighting files of ``bakefarm examples create``, the smallest example GLB, tiny GLBs and .gltf
files covering the loaders' branches, the push payload shapes GitHub, Gitea and GitLab send, and
tile EXRs baked by the real worker. Rerunning it rewrites the same files (the fuzzers' own finds,
``crash-*`` reproducers kept as regressions, are left alone).
"""

from __future__ import annotations

import argparse
import base64
import json
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

FUZZ = Path(__file__).resolve().parent
CORPUS = FUZZ / "corpus"
FIXTURE = FUZZ / "fixture"


# --------------------------------------------------------------------------- glTF


def glb(doc: dict, blob: bytes) -> bytes:
    """A GLB container: header, JSON chunk (space padded), BIN chunk (zero padded)."""
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    chunks = struct.pack("<II", len(js), 0x4E4F534A) + js
    if blob:
        chunks += struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def quad_mesh(index_type: int = 5123) -> tuple[bytes, list, list]:
    """Two triangles (a unit quad in y = 0): blob, bufferViews, accessors."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], "<f4")
    dt = {5121: "<u1", 5123: "<u2", 5125: "<u4"}[index_type]
    idx = np.array([0, 2, 1, 0, 3, 2], dt).tobytes()
    idx += b"\0" * (-len(idx) % 4)
    blob = pos.tobytes() + idx
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": 48},
             {"buffer": 0, "byteOffset": 48, "byteLength": 6 * np.dtype(dt).itemsize}]
    accessors = [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
                  "min": [0, 0, 0], "max": [1, 0, 1]},
                 {"bufferView": 1, "componentType": index_type, "count": 6, "type": "SCALAR"}]
    return blob, views, accessors


def tiny_png() -> bytes:
    """A 2x2 RGB PNG written by OIIO."""
    import OpenImageIO as oiio

    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "t.png")
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(2, 2, 3, oiio.UINT8))
        out.write_image(np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [128, 128, 128]]], np.uint8))
        out.close()
        return Path(path).read_bytes()


def gltf_seeds(examples: Path) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    # The real exporter's smallest file (bakefarm_tools.examples: POSITION, NORMAL, uint32 indices).
    smallest = min((examples / "zones").glob("*/geometry/*.glb"), key=lambda p: p.stat().st_size)
    out["example-smallest.glb"] = smallest.read_bytes()

    asset = {"version": "2.0", "generator": "bakefarm fuzz seeds"}
    for t, name in ((5121, "u8"), (5123, "u16"), (5125, "u32")):
        blob, views, accs = quad_mesh(t)
        out[f"quad-indices-{name}.glb"] = glb({
            "asset": asset, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
            "accessors": accs, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}, blob)

    blob, views, accs = quad_mesh()
    out["nodes-trs-matrix-mirror.glb"] = glb({
        "asset": asset, "scene": 0, "scenes": [{"nodes": [0, 2]}],
        "nodes": [{"children": [1], "translation": [1, 2, 3], "rotation": [0, 0.7071068, 0, 0.7071068],
                   "scale": [2, 1, 2]},
                  {"mesh": 0, "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 5, 0, 1]},
                  {"mesh": 0, "scale": [-1, 1, 1]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}],
        "materials": [{"name": "lamp", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.6, 0.4, 1]},
                       "emissiveFactor": [1, 0.5, 0.2],
                       "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 4.0}}}],
        "extensionsUsed": ["KHR_materials_emissive_strength"],
        "accessors": accs, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}, blob)

    # Strip, fan, lines and non-indexed triangles over the same 4 vertices; a stride.
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]], "<f4")
    strided = np.zeros((4, 4), "<f4")
    strided[:, :3] = pos
    blob = pos.tobytes() + strided.tobytes()
    out["modes-strip-fan-lines-stride.glb"] = glb({
        "asset": asset, "meshes": [{"primitives": [
            {"attributes": {"POSITION": 0}, "mode": 5},
            {"attributes": {"POSITION": 0}, "mode": 6},
            {"attributes": {"POSITION": 0}, "mode": 1},
            {"attributes": {"POSITION": 1}, "mode": 4}]}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
                      {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48},
                        {"buffer": 0, "byteOffset": 48, "byteLength": 64, "byteStride": 16}],
        "buffers": [{"byteLength": len(blob)}]}, blob)

    # A base colour texture: a 2x2 PNG in a bufferView (the worker averages it).
    png = tiny_png()
    blob, views, accs = quad_mesh()
    img_off = len(blob)
    blob += png + b"\0" * (-len(png) % 4)
    out["textured-png.glb"] = glb({
        "asset": asset, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "material": 0}]}],
        "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
        "textures": [{"source": 0}],
        "images": [{"bufferView": 2, "mimeType": "image/png"}],
        "accessors": accs,
        "bufferViews": views + [{"buffer": 0, "byteOffset": img_off, "byteLength": len(png)}],
        "buffers": [{"byteLength": len(blob)}]}, blob)

    # Near-valid: an accessor past its buffer (issue 9 row 2), a NaN vertex, an index past the
    # vertices, a truncated file.
    blob, views, accs = quad_mesh()
    bad = json.loads(json.dumps(accs))
    bad[0]["count"] = 400
    out["near-accessor-past-buffer.glb"] = glb({
        "asset": asset, "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "accessors": bad, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}, blob)
    nan_blob = bytearray(blob)
    nan_blob[0:4] = struct.pack("<f", float("nan"))
    out["near-nan-vertex.glb"] = glb({
        "asset": asset, "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "accessors": accs, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}, bytes(nan_blob))
    idx_blob = bytearray(blob)
    idx_blob[48:50] = struct.pack("<H", 9)
    out["near-index-past-vertices.glb"] = glb({
        "asset": asset, "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "accessors": accs, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}, bytes(idx_blob))
    out["near-truncated.glb"] = out["quad-indices-u16.glb"][:-20]

    # .gltf JSON with the buffer as a data: URI.
    blob, views, accs = quad_mesh()
    out["quad-data-uri.gltf"] = json.dumps({
        "asset": asset, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "accessors": accs, "bufferViews": views,
        "buffers": [{"byteLength": len(blob),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}]},
        indent=1).encode()
    return out


# --------------------------------------------------------------------------- TOML


def zone_seeds(examples: Path) -> dict[str, bytes]:
    out = {f"example-{p.parent.name}.toml": p.read_bytes()
           for p in sorted((examples / "zones").glob("*/zone.toml"))}
    out["auto-levels.toml"] = b"""resolution = "auto"
levels = "auto"
level_count = 4
geometry = ["geometry/ground.glb"]

[bounds]
x0 = -8.0
z0 = -8.0
x1 = 8.0
z1 = 8.0
"""
    out["all-fields.toml"] = b"""resolution = 16
levels = [0.5, 2.0, 4.5]

[bounds]
x0 = -8
z0 = -8
x1 = 8
z1 = 8

[datum]
crs = "EPSG:7415"
origin = [84879.0, 447587.0, 0.29]

[bake]
seed = 7
ao_radius = 6.0
max_bounces = 8
include_direct = true
min_valid_fraction = 0.1
tile_size = 8

[quality.preview]
samples = 4

[quality.final]
samples = 64
"""
    out["near-not-power-of-two.toml"] = b"resolution = 500\nlevels = [1]\n[bounds]\nx0 = 0\nz0 = 0\nx1 = 1\nz1 = 1\n"
    out["near-outside.toml"] = (b'resolution = 8\nlevels = [1, 1]\ngeometry = ["../zone.toml", "geometry/ground.glb"]\n'
                                b"[bounds]\nx0 = 0\nz0 = 0\nx1 = 1\nz1 = 1\n")
    out["near-bad-toml.toml"] = b"resolution = 8\nlevels = [1,\n[bounds\n"
    return out


def lighting_seeds(examples: Path) -> dict[str, bytes]:
    out = {f"example-{p.parent.parent.name}-{p.stem}.toml": p.read_bytes()
           for p in sorted((examples / "zones").glob("*/lighting/*.toml"))
           if p.parent.parent.name in ("harbour", "delft")}
    out["envmap.toml"] = b"""[sun]
azimuth = -45.0
elevation = 30.0
irradiance = 500.0

[sky]
type = "envmap"
path = "lighting/sky.hdr"
scale = 0.5
rotation = 90.0
"""
    out["constant-point-spot.toml"] = b"""[sky]
type = "constant"
radiance = [0.1, 0.2, 0.3]

[[point_lights]]
position = [0, 4, 0]
power = 60

[[spot_lights]]
position = [1, 5, 1]
direction = [0, -1, 0]
power = 100
outer_angle = 40
"""
    out["near-inner-past-outer.toml"] = (b'[sky]\ntype = "constant"\nradiance = [1, 1, 1]\n[[spot_lights]]\n'
                                         b"position = [0, 1, 0]\ndirection = [0, 0, 0]\npower = 1\n"
                                         b"outer_angle = 10\ninner_angle = 20\n")
    out["near-envmap-outside.toml"] = b'[sky]\ntype = "envmap"\npath = "../../etc/passwd.exr"\n'
    return out


# --------------------------------------------------------------------------- webhooks


def http_like(headers: dict[str, str], body: dict) -> bytes:
    """The harness's input format: header lines, an empty line, the raw body."""
    head = "".join(f"{k}: {v}\n" for k, v in headers.items())
    return (head + "\n").encode() + json.dumps(body, indent=1).encode()


def webhook_seeds() -> dict[str, bytes]:
    sha = "9f1c6e0a3b5d7c2e4f6a8b0c1d3e5f7a9b1c3d5e"
    before = "0" * 40
    gh_repo = {"id": 1, "name": "assets", "full_name": "studio/assets",
               "clone_url": "https://github.com/studio/assets.git", "ssh_url": "git@github.com:studio/assets.git",
               "git_url": "git://github.com/studio/assets.git", "html_url": "https://github.com/studio/assets",
               "url": "https://api.github.com/repos/studio/assets", "default_branch": "main"}
    gh_push = {"ref": "refs/heads/main", "before": before, "after": sha, "created": False, "deleted": False,
               "forced": False, "repository": gh_repo, "pusher": {"name": "artist", "email": "a@studio"},
               "head_commit": {"id": sha, "message": "harbour: taller crane", "added": [], "removed": [],
                               "modified": ["zones/harbour/geometry/buildings.glb"]},
               "commits": [{"id": sha, "message": "harbour: taller crane", "distinct": True}]}
    gitea_repo = {"id": 3, "name": "assets", "full_name": "studio/assets",
                  "clone_url": "http://gitea.local:3000/studio/assets.git",
                  "ssh_url": "git@gitea.local:studio/assets.git", "html_url": "http://gitea.local:3000/studio/assets"}
    gl_project = {"id": 15, "name": "assets", "path_with_namespace": "studio/assets",
                  "git_http_url": "https://gitlab.example.com/studio/assets.git",
                  "git_ssh_url": "git@gitlab.example.com:studio/assets.git",
                  "web_url": "https://gitlab.example.com/studio/assets", "default_branch": "main"}
    gl_push = {"object_kind": "push", "event_name": "push", "before": before, "after": sha,
               "ref": "refs/heads/main", "checkout_sha": sha, "user_username": "artist", "project": gl_project,
               "repository": {"name": "assets", "url": gl_project["git_ssh_url"],
                              "homepage": gl_project["web_url"], "git_http_url": gl_project["git_http_url"],
                              "git_ssh_url": gl_project["git_ssh_url"]},
               "commits": [{"id": sha, "message": "harbour: taller crane"}], "total_commits_count": 1}
    return {
        "github-push.txt": http_like({"X-GitHub-Event": "push", "X-GitHub-Delivery": "72d3162e-cc78-11e3",
                                      "X-Hub-Signature-256": "sha256=" + "0" * 64,
                                      "Content-Type": "application/json"}, gh_push),
        "github-ping.txt": http_like({"X-GitHub-Event": "ping", "X-Hub-Signature-256": "sha256=" + "0" * 64},
                                     {"zen": "Keep it logically awesome.", "hook_id": 1, "repository": gh_repo}),
        "github-other-branch.txt": http_like({"X-GitHub-Event": "push"},
                                             {**gh_push, "ref": "refs/tags/v1", "after": "x" * 40}),
        "gitea-push.txt": http_like({"X-Gitea-Event": "push", "X-GitHub-Event": "push",
                                     "X-Gitea-Signature": "0" * 64, "X-Gitea-Delivery": "f6266f16"},
                                    {**gh_push, "repository": gitea_repo}),
        "gitlab-push.txt": http_like({"X-Gitlab-Event": "Push Hook", "X-Gitlab-Token": "not-the-token"}, gl_push),
        "gitlab-tag.txt": http_like({"X-Gitlab-Event": "Tag Push Hook", "X-Gitlab-Token": "t"},
                                    {**gl_push, "object_kind": "tag_push", "ref": "refs/tags/v1"}),
        "near-not-object.txt": b"X-GitHub-Event: push\n\n[1, 2, 3]",
        "near-no-headers.txt": b"\n\n{\"ref\": null, \"repository\": []}",
    }


# --------------------------------------------------------------------------- tile EXRs


def exr_seeds(worker: Path) -> dict[str, bytes]:
    """8x8 tiles of each product, baked by the real worker from a one-quad zone."""
    out: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        geometry = tmp / "quad.glb"
        geometry.write_bytes(gltf_seeds_quad())
        for product in ("irradiance", "ao", "height"):
            job = {
                "schema": "bakefarm.job/1", "job_id": f"fuzz-{product}",
                "zone": {"name": "fuzz", "bounds": {"x0": -1.0, "z0": -1.0, "x1": 2.0, "z1": 2.0},
                         "resolution": 8, "levels": [0.5], "geometry": [{"path": str(geometry)}]},
                "lighting": {"sun": {"direction": [0.3, 0.8, -0.5], "irradiance": [800, 800, 800]},
                             "sky": {"type": "constant", "radiance": [0.5, 0.6, 0.9]}},
                "product": product, "level": 0, "tile": {"x": 0, "y": 0, "width": 8, "height": 8},
                "samples": 4, "seed": 1,
            }
            (tmp / "job.json").write_text(json.dumps(job))
            exr = tmp / f"{product}.exr"
            subprocess.run([str(worker), "bake", "--job", str(tmp / "job.json"), "--out", str(exr)],
                           check=True, capture_output=True, timeout=120)
            out[f"worker-{product}-8x8.exr"] = exr.read_bytes()
    # issue 9 row 4: the header intact, the pixels cut short or overwritten
    data = out["worker-ao-8x8.exr"]
    out["near-ao-truncated.exr"] = data[:-40]
    out["near-ao-pixels-overwritten.exr"] = data[:-80] + b"\x55" * 80
    return out


def gltf_seeds_quad() -> bytes:
    blob, views, accs = quad_mesh()
    # 3 m x 3 m so the tile's texels see it
    pos = np.array([[-1, 0, -1], [2, 0, -1], [2, 0, 2], [-1, 0, 2]], "<f4").tobytes()
    blob = pos + blob[48:]
    accs[0]["min"], accs[0]["max"] = [-1, 0, -1], [2, 0, 2]
    return glb({"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
                "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
                "accessors": accs, "bufferViews": views, "buffers": [{"byteLength": len(blob)}]}, blob)


# --------------------------------------------------------------------------- fixture


def write_fixture() -> None:
    """The zone folder the TOML harnesses load around their input (glb + sky map)."""
    import OpenImageIO as oiio

    FIXTURE.mkdir(exist_ok=True)
    blob, views, accs = quad_mesh()
    (FIXTURE / "tiny.glb").write_bytes(gltf_seeds_quad())
    spec = oiio.ImageSpec(4, 2, 3, oiio.FLOAT)
    out = oiio.ImageOutput.create(str(FIXTURE / "sky.hdr"))
    out.open(str(FIXTURE / "sky.hdr"), spec)
    out.write_image(np.full((2, 4, 3), 0.5, np.float32))
    out.close()


def write(name: str, seeds: dict[str, bytes]) -> None:
    d = CORPUS / name
    d.mkdir(parents=True, exist_ok=True)
    for fname, data in seeds.items():
        (d / fname).write_bytes(data)
    print(f"{name}: {len(seeds)} seeds")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", type=Path, required=True, help="the built bakefarm-worker")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        examples = Path(tmp) / "examples"
        subprocess.run([str(Path(sys.executable).parent / "bakefarm"), "examples", "create", str(examples)],
                       check=True, capture_output=True, timeout=600)
        write("zone_toml", zone_seeds(examples))
        write("lighting_toml", lighting_seeds(examples))
        gl = gltf_seeds(examples)
        write("gltf_python", gl)
        write("gltf_cpp", gl)
    write("webhook", webhook_seeds())
    write("verify_exr", exr_seeds(args.worker.resolve()))
    write_fixture()
    return 0


if __name__ == "__main__":
    sys.exit(main())
