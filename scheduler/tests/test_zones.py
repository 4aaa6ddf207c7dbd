"""zones.py: valid zones load; every bad input is rejected through the CLI with exit code 2
and a one-line message naming the file and the field."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
import zonekit

from bakefarm.cli import main
from bakefarm.zones import (
    AssetError,
    content_hash,
    list_times_of_day,
    load_lighting,
    load_zone,
    sha256_file,
    sun_direction,
)


@pytest.fixture
def zone_dir(tmp_path) -> Path:
    return zonekit.make_zone(tmp_path)


# --------------------------------------------------------------------------- valid input


def test_valid_zone_loads(zone_dir):
    z = load_zone(zone_dir)
    assert z.name == "harbour"
    assert z.resolution == 32
    assert z.levels == (1.0, 3.0, 6.0)
    assert (z.bounds.x0, z.bounds.z0, z.bounds.x1, z.bounds.z1) == (-16.0, -16.0, 16.0, 16.0)
    assert z.bake.seed == 7 and z.bake.tile_size == 16 and z.bake.ao_radius == 5.0
    assert z.samples("preview") == 4 and z.samples("final") == 64
    assert z.datum.crs == "EPSG:7415" and z.datum.origin == (84600.0, 447000.0, 0.0)
    assert [g.rel for g in z.geometry] == ["geometry/ground.glb"]
    assert z.geometry[0].path.is_absolute()
    assert z.geometry[0].sha256 == sha256_file(zone_dir / "geometry" / "ground.glb")
    assert z.level_size(0) == 32 and z.level_size(2) == 8
    assert list_times_of_day(z) == ["dusk", "noon"]


def test_defaults_and_geometry_scan(zone_dir):
    (zone_dir / "zone.toml").write_text(
        "resolution = 64\nlevels = [2.0]\n[bounds]\nx0 = 0\nz0 = 0\nx1 = 10\nz1 = 20\n")
    (zone_dir / "geometry" / "a.gltf").write_text(json.dumps({"asset": {"version": "2.0"}}))
    (zone_dir / "geometry" / "b.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 0 1\nf 1 2 3\n")
    (zone_dir / "geometry" / "notes.txt").write_text("ignored")
    z = load_zone(zone_dir)
    assert [g.rel for g in z.geometry] == ["geometry/a.gltf", "geometry/b.obj", "geometry/ground.glb"]
    assert z.bake.seed == 1 and z.bake.tile_size == 128 and z.bake.min_valid_fraction == 0.05
    assert z.bake.include_direct is False and z.bake.max_bounces == 64 and z.bake.ao_radius == 10.0
    assert z.samples("preview") == 16 and z.samples("final") == 2048  # bakefarm.estimators.FINAL_SAMPLES
    assert z.datum is None
    assert isinstance(z.bounds.x0, float)


def test_geometry_dependencies_are_hashed(zone_dir):
    (zone_dir / "geometry" / "sub").mkdir()
    (zone_dir / "geometry" / "sub" / "m.bin").write_bytes(b"\0" * 12)
    (zone_dir / "geometry" / "sub" / "m.gltf").write_text(json.dumps(
        {"asset": {"version": "2.0"}, "buffers": [{"uri": "m.bin", "byteLength": 12}]}))
    (zone_dir / "geometry" / "b.obj").write_text("mtllib b.mtl\nv 0 0 0\n")
    (zone_dir / "geometry" / "b.mtl").write_text("newmtl x\nKd 0.5 0.5 0.5\n")
    text = (zone_dir / "zone.toml").read_text().replace(
        'geometry = ["geometry/ground.glb"]',
        'geometry = ["geometry/ground.glb", "geometry/sub/m.gltf", "geometry/b.obj"]')
    (zone_dir / "zone.toml").write_text(text)
    z = load_zone(zone_dir)
    files = {p.name for p in z.input_files()}
    assert {"zone.toml", "ground.glb", "m.gltf", "m.bin", "b.obj", "b.mtl"} <= files
    h1 = z.geometry_hash()
    (zone_dir / "geometry" / "sub" / "m.bin").write_bytes(b"\1" * 12)
    assert load_zone(zone_dir).geometry_hash() != h1


def test_content_hash_is_order_independent(zone_dir):
    a, b = zone_dir / "zone.toml", zone_dir / "lighting" / "noon.toml"
    assert content_hash([a, b], root=zone_dir) == content_hash([b, a], root=zone_dir)
    assert content_hash([a], root=zone_dir) != content_hash([a, b], root=zone_dir)


def test_lighting_to_job_form(zone_dir):
    z = load_zone(zone_dir)
    L = load_lighting(z, "noon").to_job()
    el, az = math.radians(35.0), math.radians(135.0)
    assert L["sun"]["direction"] == pytest.approx(
        [math.cos(el) * math.sin(az), math.sin(el), -math.cos(el) * math.cos(az)])
    assert L["sun"]["irradiance"] == pytest.approx([900.0, 864.0, 810.0])
    assert L["sun"]["angular_radius"] == pytest.approx(math.radians(0.27))
    assert L["sky"] == {"type": "gradient", "zenith": [0.25, 0.45, 0.9],
                        "horizon": [0.7, 0.8, 0.95], "ground": [0.1, 0.1, 0.1]}
    (p,) = L["point_lights"]
    assert p["position"] == [10.0, 4.0, -3.0]
    assert p["intensity"] == pytest.approx([200 / (4 * math.pi) * c for c in (1.0, 0.8, 0.6)])
    (s,) = L["spot_lights"]
    assert s["direction"] == pytest.approx([0.0, -1.0, 0.0])  # normalised
    co = math.cos(math.radians(40.0))
    assert s["cos_outer"] == pytest.approx(co)
    assert s["cos_inner"] == pytest.approx(math.cos(math.radians(30.0)))
    assert s["intensity"] == pytest.approx([500 / (2 * math.pi * (1 - co))] * 3)

    D = load_lighting(z, "dusk").to_job()
    assert "sun" not in D and D["point_lights"] == [] and D["spot_lights"] == []
    assert D["sky"]["type"] == "envmap"
    assert Path(D["sky"]["path"]).is_absolute()
    assert Path(D["sky"]["path"]) == (zone_dir / "sky" / "dusk.exr").resolve()
    assert D["sky"]["scale"] == 2.0
    assert D["sky"]["rotation"] == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("az,el,want", [
    (0.0, 0.0, (0.0, 0.0, -1.0)),     # north = -z
    (90.0, 0.0, (1.0, 0.0, 0.0)),     # east = +x
    (180.0, 0.0, (0.0, 0.0, 1.0)),
    (270.0, 0.0, (-1.0, 0.0, 0.0)),
    (123.0, 90.0, (0.0, 1.0, 0.0)),   # zenith
])
def test_sun_direction_convention(az, el, want):
    assert sun_direction(az, el) == pytest.approx(want, abs=1e-12)


def test_validate_ok(zone_dir, capsys):
    assert main(["validate", str(zone_dir)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("OK harbour") and "dusk, noon" in out


def test_asset_error_str():
    e = AssetError("zones/harbour/zone.toml", "resolution", "500 is not a power of two")
    assert str(e) == "zones/harbour/zone.toml: field 'resolution': 500 is not a power of two"
    assert str(AssetError("a.toml", None, "file not found")) == "a.toml: file not found"


def test_message_path_relative_to_zone_parent(tmp_path):
    z = tmp_path / "assets" / "harbour"
    z.mkdir(parents=True)
    (z / "zone.toml").write_text("resolution = 500\nlevels = [1]\n[bounds]\nx0=0\nz0=0\nx1=1\nz1=1\n")
    with pytest.raises(AssetError) as ei:
        load_zone(z)
    assert str(ei.value) == "harbour/zone.toml: field 'resolution': 500 is not a power of two"
    # inside an asset repo (parent folder "zones") the path starts at zones/
    z2 = tmp_path / "repo" / "zones" / "harbour"
    shutil.copytree(z, z2)
    with pytest.raises(AssetError) as ei:
        load_zone(z2)
    assert str(ei.value).startswith("zones/harbour/zone.toml: field 'resolution'")


# --------------------------------------------------------------------------- bad input


def sub(rel, old, new):
    def f(z: Path):
        p = z / rel
        text = p.read_text()
        assert old in text, (old, rel)
        p.write_text(text.replace(old, new, 1))
    return f


def append(rel, text):
    def f(z: Path):
        p = z / rel
        p.write_text(p.read_text() + "\n" + text + "\n")
    return f


def prepend(rel, text):
    def f(z: Path):
        p = z / rel
        p.write_text(text + "\n" + p.read_text())
    return f


def write(rel, data):
    def f(z: Path):
        p = z / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, bytes):
            p.write_bytes(data)
        else:
            p.write_text(data)
    return f


def both(*fs):
    def f(z):
        for g in fs:
            g(z)
    return f


def delete(rel):
    return lambda z: (z / rel).unlink()


def symlink_outside(z: Path):
    outside = z.parent.parent / "outside.glb"
    outside.write_bytes(zonekit.glb_bytes())
    (z / "geometry" / "link.glb").symlink_to(outside)
    sub("zone.toml", '"geometry/ground.glb"', '"geometry/link.glb"')(z)


def geom(text):
    return sub("zone.toml", 'geometry = ["geometry/ground.glb"]', f"geometry = {text}")


Z = "harbour/zone.toml"
NOON = "harbour/lighting/noon.toml"
DUSK = "harbour/lighting/dusk.toml"
GLB = "harbour/geometry/ground.glb"

# (id, mutation, file named in the message, field named (None: whole file), text of the why)
BAD = [
    # whole-file problems
    ("toml-malformed", sub("zone.toml", "resolution = 32", "resolution 32"), Z, None, "line 1"),
    ("toml-malformed-nested", sub("zone.toml", "x1 = 16.0", "x1 = [16.0"), Z, None, "invalid TOML"),
    ("toml-missing", delete("zone.toml"), Z, None, "file not found"),
    ("toml-not-utf8", write("zone.toml", b"resolution = 32 # \xff\n"), Z, None, "UTF-8"),
    ("zone-name", None, "Harbour", "name", "not a valid zone name"),
    # unknown fields at any nesting
    ("unknown-top", prepend("zone.toml", "resolutoin = 64"), Z, "resolutoin", "unknown field"),
    ("unknown-bounds", sub("zone.toml", "x0 = -16.0", "x0 = -16.0\ny0 = 1.0"), Z, "bounds.y0", "unknown field"),
    ("unknown-bake", sub("zone.toml", "seed = 7", "seed = 7\nsed = 3"), Z, "bake.sed", "unknown field"),
    ("unknown-datum", sub("zone.toml", 'crs = "EPSG:7415"', 'crs = "EPSG:7415"\nepsg = 1'),
     Z, "datum.epsg", "unknown field"),
    ("unknown-quality-field", sub("zone.toml", "samples = 4", "samples = 4\nsample = 3"), Z,
     "quality.preview.sample", "unknown field"),
    ("unknown-quality-name", append("zone.toml", "[quality.draft]\nsamples = 2"), Z, "quality.draft", "unknown field"),
    # resolution
    ("resolution-string", sub("zone.toml", "resolution = 32", 'resolution = "32"'),
     Z, "resolution", "expected an integer"),
    ("resolution-float", sub("zone.toml", "resolution = 32", "resolution = 32.0"),
     Z, "resolution", "expected an integer"),
    ("resolution-bool", sub("zone.toml", "resolution = 32", "resolution = true"),
     Z, "resolution", "expected an integer"),
    ("resolution-npot", sub("zone.toml", "resolution = 32", "resolution = 48"),
     Z, "resolution", "48 is not a power of two"),
    ("resolution-negative", sub("zone.toml", "resolution = 32", "resolution = -32"),
     Z, "resolution", "not a power of two"),
    ("resolution-small", sub("zone.toml", "resolution = 32", "resolution = 4"), Z, "resolution", "outside 8..8192"),
    ("resolution-huge", sub("zone.toml", "resolution = 32", "resolution = 16384"), Z, "resolution", "outside 8..8192"),
    ("resolution-missing", sub("zone.toml", "resolution = 32", ""), Z, "resolution", "required"),
    # levels
    ("levels-empty", sub("zone.toml", "levels = [1.0, 3.0, 6.0]", "levels = []"), Z, "levels", "empty"),
    ("levels-equal", sub("zone.toml", "levels = [1.0, 3.0, 6.0]", "levels = [1.0, 1.0, 6.0]"),
     Z, "levels", "strictly increase"),
    ("levels-decreasing", sub("zone.toml", "levels = [1.0, 3.0, 6.0]", "levels = [6.0, 3.0]"),
     Z, "levels", "strictly increase"),
    ("levels-too-many", sub("zone.toml", "levels = [1.0, 3.0, 6.0]", "levels = [1, 2, 3, 4, 5, 6, 7]"), Z,
     "levels", "at most 6 levels"),
    ("levels-string", sub("zone.toml", "levels = [1.0, 3.0, 6.0]", 'levels = [1.0, "3"]'),
     Z, "levels[1]", "expected a number"),
    ("levels-not-array", sub("zone.toml", "levels = [1.0, 3.0, 6.0]", "levels = 3.0"),
     Z, "levels", "expected an array"),
    ("levels-nan", sub("zone.toml", "levels = [1.0, 3.0, 6.0]", "levels = [1.0, nan]"), Z, "levels[1]", "finite"),
    ("levels-absurd", sub("zone.toml", "levels = [1.0, 3.0, 6.0]", "levels = [1.0, 1e9]"), Z, "levels[1]", "at most"),
    ("levels-missing", sub("zone.toml", "levels = [1.0, 3.0, 6.0]", ""), Z, "levels", "required"),
    # bounds
    ("bounds-missing", sub("zone.toml", "[bounds]\nx0 = -16.0\nz0 = -16.0\nx1 = 16.0\nz1 = 16.0\n", ""), Z,
     "bounds", "required"),
    ("bounds-field-missing", sub("zone.toml", "z1 = 16.0\n", ""), Z, "bounds.z1", "required"),
    ("bounds-zero-size", sub("zone.toml", "x1 = 16.0", "x1 = -16.0"), Z, "bounds.x1", "must be greater than x0"),
    ("bounds-negative-size", sub("zone.toml", "z1 = 16.0", "z1 = -20.0"), Z, "bounds.z1", "must be greater than z0"),
    ("bounds-absurd-size", sub("zone.toml", "x1 = 16.0", "x1 = 200000.0"), Z, "bounds.x1", "exceeds"),
    ("bounds-nan", sub("zone.toml", "x0 = -16.0", "x0 = nan"), Z, "bounds.x0", "finite"),
    ("bounds-inf", sub("zone.toml", "z0 = -16.0", "z0 = -inf"), Z, "bounds.z0", "finite"),
    ("bounds-string", sub("zone.toml", "x0 = -16.0", 'x0 = "west"'), Z, "bounds.x0", "expected a number"),
    ("bounds-not-table", both(sub("zone.toml", "[bounds]\nx0 = -16.0\nz0 = -16.0\nx1 = 16.0\nz1 = 16.0\n", ""),
                              prepend("zone.toml", "bounds = [1, 2, 3, 4]")), Z, "bounds", "expected a table"),
    # datum
    ("datum-crs-missing", sub("zone.toml", 'crs = "EPSG:7415"\n', ""), Z, "datum.crs", "required"),
    ("datum-origin-short", sub("zone.toml", "origin = [84600.0, 447000.0, 0.0]", "origin = [84600.0, 447000.0]"),
     Z, "datum.origin", "3 finite numbers"),
    # bake
    ("seed-negative", sub("zone.toml", "seed = 7", "seed = -1"), Z, "bake.seed", "less than 0"),
    ("seed-float", sub("zone.toml", "seed = 7", "seed = 7.5"), Z, "bake.seed", "expected an integer"),
    ("ao-radius-zero", sub("zone.toml", "ao_radius = 5.0", "ao_radius = 0.0"), Z, "bake.ao_radius", "greater than 0"),
    ("max-bounces-zero", sub("zone.toml", "max_bounces = 16", "max_bounces = 0"), Z, "bake.max_bounces", "less than 1"),
    ("include-direct-string", sub("zone.toml", "include_direct = false", 'include_direct = "no"'), Z,
     "bake.include_direct", "expected true or false"),
    ("min-valid-fraction-range", sub("zone.toml", "min_valid_fraction = 0.05", "min_valid_fraction = 1.5"), Z,
     "bake.min_valid_fraction", "at most 1"),
    ("tile-size-zero", sub("zone.toml", "tile_size = 16", "tile_size = 0"), Z, "bake.tile_size", "less than 1"),
    ("bake-table-typo", sub("zone.toml", "[bake]\n", "[bakex]\n"), Z, "bakex", "unknown field"),
    ("samples-zero", sub("zone.toml", "samples = 4", "samples = 0"), Z, "quality.preview.samples", "less than 1"),
    ("samples-huge", sub("zone.toml", "samples = 64", "samples = 100000000"),
     Z, "quality.final.samples", "greater than"),
    # geometry list
    ("geometry-missing-file", geom('["geometry/missing.glb"]'), Z, "geometry[0]", "file not found"),
    ("geometry-traversal", geom('["../other/city.glb"]'), Z, "geometry[0]", "outside the zone folder"),
    ("geometry-traversal-deep", geom('["geometry/../../../etc/passwd.glb"]'),
     Z, "geometry[0]", "outside the zone folder"),
    ("geometry-absolute", geom('["/etc/city.glb"]'), Z, "geometry[0]", "absolute path"),
    ("geometry-symlink-escape", symlink_outside, Z, "geometry[0]", "outside the zone folder"),
    ("geometry-extension", both(write("geometry/city.fbx", b"x"), geom('["geometry/city.fbx"]')), Z,
     "geometry[0]", "unsupported geometry type"),
    ("geometry-not-list", geom('"geometry/ground.glb"'), Z, "geometry", "expected an array"),
    ("geometry-entry-type", geom("[1]"), Z, "geometry[0]", "expected a path string"),
    ("geometry-duplicate", geom('["geometry/ground.glb", "geometry/./ground.glb"]'), Z, "geometry[1]", "listed twice"),
    ("geometry-folder", both(lambda z: (z / "geometry" / "d.glb").mkdir(), geom('["geometry/d.glb"]')), Z,
     "geometry[0]", "not a file"),
    # geometry file sanity
    ("glb-magic", write("geometry/ground.glb", zonekit.glb_bytes(magic=b"glTf")), GLB, "header", "magic"),
    ("glb-version", write("geometry/ground.glb", zonekit.glb_bytes(version=1)), GLB, "header", "version 1"),
    ("glb-truncated", lambda z: (z / "geometry/ground.glb").write_bytes(zonekit.glb_bytes()[:-8]), GLB,
     "header", "truncated"),
    ("glb-json", write("geometry/ground.glb", zonekit.glb_bytes(json_override=b'{"asset": ')), GLB,
     "JSON chunk", "does not parse"),
    ("glb-asset-version", write("geometry/ground.glb", zonekit.glb_bytes(asset_version="1.0")), GLB,
     "asset.version", "not glTF 2"),
    ("glb-empty", write("geometry/ground.glb", b""), GLB, "header", "magic"),
    ("gltf-json", both(write("geometry/a.gltf", "{nope"), geom('["geometry/a.gltf"]')), "harbour/geometry/a.gltf",
     "JSON", "does not parse"),
    ("gltf-buffer-escape", both(write("geometry/a.gltf", json.dumps(
        {"asset": {"version": "2.0"}, "buffers": [{"uri": "../../secret.bin"}]})), geom('["geometry/a.gltf"]')),
     "harbour/geometry/a.gltf", "buffers[0].uri", "outside the zone folder"),
    ("gltf-image-missing", both(write("geometry/a.gltf", json.dumps(
        {"asset": {"version": "2.0"}, "images": [{"uri": "tex.png"}]})), geom('["geometry/a.gltf"]')),
     "harbour/geometry/a.gltf", "images[0].uri", "file not found"),
    ("obj-mtllib-missing", both(write("geometry/a.obj", "mtllib a.mtl\nv 0 0 0\n"), geom('["geometry/a.obj"]')),
     "harbour/geometry/a.obj", "mtllib (line 1)", "file not found"),
    # lighting
    ("lighting-malformed", sub("lighting/noon.toml", "azimuth = 135.0", "azimuth = = 135.0"), NOON, None, "line 2"),
    ("lighting-unknown-top", append("lighting/noon.toml", "[moon]\nphase = 1"), NOON, "moon", "unknown field"),
    ("lighting-unknown-sun", sub("lighting/noon.toml", "azimuth = 135.0", "azimut = 135.0"), NOON, "sun.azimut",
     "unknown field"),
    ("lighting-bad-name", write("lighting/Noon2.toml", ""), "harbour/lighting/Noon2.toml", "name",
     "not a valid time-of-day name"),
    ("sun-elevation-high", sub("lighting/noon.toml", "elevation = 35.0", "elevation = 95.0"), NOON, "sun.elevation",
     "at most 90"),
    ("sun-elevation-low", sub("lighting/noon.toml", "elevation = 35.0", "elevation = -91.0"), NOON, "sun.elevation",
     "at least -90"),
    ("sun-irradiance-missing", sub("lighting/noon.toml", "irradiance = 900.0\n", ""),
     NOON, "sun.irradiance", "required"),
    ("sun-irradiance-negative", sub("lighting/noon.toml", "irradiance = 900.0", "irradiance = -1.0"), NOON,
     "sun.irradiance", "at least 0"),
    ("sun-angular-radius", sub("lighting/noon.toml", "angular_radius = 0.27", "angular_radius = -0.1"), NOON,
     "sun.angular_radius", "at least 0"),
    ("sun-angular-radius-huge", sub("lighting/noon.toml", "angular_radius = 0.27", "angular_radius = 30.0"), NOON,
     "sun.angular_radius", "at most 20"),
    ("color-two", sub("lighting/noon.toml", "color = [1.0, 0.96, 0.9]", "color = [1.0, 0.96]"), NOON, "sun.color",
     "3 non-negative finite numbers"),
    ("color-negative", sub("lighting/noon.toml", "color = [1.0, 0.96, 0.9]", "color = [1.0, -0.5, 0.9]"), NOON,
     "sun.color", "negative"),
    ("color-nan", sub("lighting/noon.toml", "color = [1.0, 0.96, 0.9]", "color = [1.0, nan, 0.9]"), NOON,
     "sun.color", "nan"),
    ("color-inf", sub("lighting/noon.toml", "color = [1.0, 0.8, 0.6]", "color = [inf, 0.8, 0.6]"), NOON,
     "point_lights[0].color", "inf"),
    ("color-string", sub("lighting/noon.toml", "zenith = [0.25, 0.45, 0.9]", 'zenith = ["blue", 0.45, 0.9]'), NOON,
     "sky.zenith", "element 0"),
    ("color-not-array", sub("lighting/noon.toml", "ground = [0.1, 0.1, 0.1]", "ground = 0.1"), NOON,
     "sky.ground", "3 non-negative finite numbers"),
    ("sky-missing", sub("lighting/noon.toml", '[sky]\ntype = "gradient"\nzenith = [0.25, 0.45, 0.9]\n'
                        'horizon = [0.7, 0.8, 0.95]\nground = [0.1, 0.1, 0.1]\n', ""), NOON, "sky", "required"),
    ("sky-type", sub("lighting/noon.toml", 'type = "gradient"', 'type = "hdri"'), NOON, "sky.type", "not one of"),
    ("sky-field-missing", sub("lighting/noon.toml", "horizon = [0.7, 0.8, 0.95]\n", ""),
     NOON, "sky.horizon", "required"),
    ("sky-field-of-other-type",
     sub("lighting/noon.toml", 'type = "gradient"', 'type = "constant"\nradiance = [1, 1, 1]'),
     NOON, "sky.zenith", "unknown field"),
    ("envmap-traversal", sub("lighting/dusk.toml", 'path = "sky/dusk.exr"', 'path = "../../sky.exr"'), DUSK,
     "sky.path", "outside the zone folder"),
    ("envmap-absolute", sub("lighting/dusk.toml", 'path = "sky/dusk.exr"', 'path = "/tmp/sky.exr"'), DUSK,
     "sky.path", "absolute path"),
    ("envmap-missing", sub("lighting/dusk.toml", 'path = "sky/dusk.exr"', 'path = "sky/none.exr"'), DUSK,
     "sky.path", "file not found"),
    ("envmap-extension", both(write("sky/dusk.png", b"png"), sub("lighting/dusk.toml", "dusk.exr", "dusk.png")), DUSK,
     "sky.path", "unsupported sky map type"),
    ("envmap-garbage", write("sky/dusk.exr", b"this is not an exr"), DUSK, "sky.path", "cannot be read"),
    ("envmap-scale", sub("lighting/dusk.toml", "scale = 2.0", "scale = -2.0"), DUSK, "sky.scale", "at least 0"),
    ("point-power-negative", sub("lighting/noon.toml", "power = 200.0", "power = -200.0"), NOON,
     "point_lights[0].power", "at least 0"),
    ("point-position-short", sub("lighting/noon.toml", "position = [10.0, 4.0, -3.0]", "position = [10.0, 4.0]"), NOON,
     "point_lights[0].position", "3 finite numbers"),
    ("point-unknown", sub("lighting/noon.toml", "power = 200.0", "power = 200.0\nintensity = 3.0"), NOON,
     "point_lights[0].intensity", "unknown field"),
    ("point-not-tables", prepend("lighting/dusk.toml", "point_lights = 3"),
     DUSK, "point_lights", "expected an array of tables"),
    ("spot-zero-direction",
     sub("lighting/noon.toml", "direction = [0.0, -2.0, 0.0]", "direction = [0.0, 0.0, 0.0]"), NOON,
     "spot_lights[0].direction", "zero vector"),
    ("spot-outer-zero", sub("lighting/noon.toml", "outer_angle = 40.0", "outer_angle = 0.0"), NOON,
     "spot_lights[0].outer_angle", "greater than 0"),
    ("spot-outer-wide", sub("lighting/noon.toml", "outer_angle = 40.0", "outer_angle = 120.0"), NOON,
     "spot_lights[0].outer_angle", "at most 90"),
    ("spot-inner-gt-outer", sub("lighting/noon.toml", "inner_angle = 30.0", "inner_angle = 50.0"), NOON,
     "spot_lights[0].inner_angle", "must not exceed outer_angle"),
    ("spot-second-entry", append("lighting/noon.toml", "[[spot_lights]]\nposition = [0, 1, 0]\ndirection = [0, -1, 0]\n"
                                 "power = 1.0\nouter_angle = 10.0\ncolour = [1, 1, 1]"),
     NOON, "spot_lights[1].colour", "unknown field"),
]


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_input_rejected(case, tmp_path, capsys):
    name, mutate, shown, fieldname, why = case
    if name == "zone-name":
        z = zonekit.make_zone(tmp_path, name="Harbour")
    else:
        z = zonekit.make_zone(tmp_path)
        mutate(z)
    rc = main(["validate", str(z)])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    msg = lines[0]
    assert msg.startswith("bakefarm: error: "), msg
    assert "Traceback" not in err
    assert shown + ":" in msg, msg
    if fieldname is not None:
        assert f"field '{fieldname}'" in msg, msg
    assert why in msg, msg


def test_missing_zone_folder(tmp_path, capsys):
    rc = main(["validate", str(tmp_path / "nope")])
    err = capsys.readouterr().err
    assert rc == 2 and "nope: zone folder not found" in err


def test_missing_lighting_file_via_bake(zone_dir, tmp_path, capsys):
    rc = main(["bake", str(zone_dir), "--tod", "midnight", "--out", str(tmp_path / "out"),
               "--worker", "/nonexistent"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "harbour/lighting/midnight.toml: file not found (available: dusk, noon)" in err


def test_bad_tod_name_via_bake(zone_dir, tmp_path, capsys):
    rc = main(["bake", str(zone_dir), "--tod", "../noon", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "not a valid time-of-day name" in err


def test_errors_are_loadable_directly(zone_dir):
    sub("zone.toml", "resolution = 32", "resolution = 500")(zone_dir)
    with pytest.raises(AssetError) as ei:
        load_zone(zone_dir)
    assert ei.value.field == "resolution"
    assert ei.value.path.endswith("harbour/zone.toml")
