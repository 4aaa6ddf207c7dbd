"""bakefarm.placement and levels = "auto" / resolution = "auto" in zone.toml."""

from __future__ import annotations

import numpy as np
import pytest
import zonekit

from bakefarm import placement
from bakefarm.placement import auto_resolution, height_field, read_triangles
from bakefarm.zones import AssetError, load_zone


def _box(x0, x1, y0, y1, z0, z1):
    """Triangles (non-indexed positions) of a closed box."""
    c = [(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    out = []
    for a, b, cc, d in quads:
        out += [c[a], c[b], c[cc], c[a], c[cc], c[d]]
    return out


def _town_zone(tmp_path, levels='"auto"', resolution="64", extra=""):
    ground = [(-40, 0, -40), (-40, 0, 40), (40, 0, 40), (-40, 0, -40), (40, 0, 40), (40, 0, -40)]
    buildings = _box(-20, -8, 0, 24, -20, 4) + _box(6, 18, 0, 9, -6, 16)
    toml = (f"resolution = {resolution}\nlevels = {levels}\n{extra}"
            'geometry = ["geometry/ground.glb", "geometry/town.glb"]\n\n'
            "[bounds]\nx0 = -32.0\nz0 = -32.0\nx1 = 32.0\nz1 = 32.0\n")
    z = zonekit.make_zone(tmp_path / "assets", name="town", zone_toml=toml)
    (z / "geometry" / "ground.glb").write_bytes(zonekit.glb_bytes(ground))
    (z / "geometry" / "town.glb").write_bytes(zonekit.glb_bytes(buildings))
    return z


def test_height_field_sees_the_buildings(tmp_path):
    z = _town_zone(tmp_path, levels="[1.0, 3.0]")
    zone = load_zone(z)
    H = height_field(read_triangles([g.path for g in zone.geometry]), (-32, -32, 32, 32), 32)
    assert H.shape == (32, 32)
    # cell centres: x = -32 + (i + 0.5) * 2
    assert H[8, 8] == pytest.approx(24.0)  # x = -15, z = -15: the tall block
    assert H[20, 24] == pytest.approx(9.0)  # x = 17, z = 9: the low block
    assert H[28, 4] == pytest.approx(0.0)  # open ground


def test_auto_levels_fit_the_scene(tmp_path):
    z = _town_zone(tmp_path)
    zone = load_zone(z)
    assert zone.levels_auto and not zone.resolution_auto
    hs = zone.levels
    assert len(hs) == 7  # min(9, log2(64) + 1)
    assert all(b > a for a, b in zip(hs, hs[1:], strict=False))
    assert hs[:3] == (1.0, 3.0, 6.0)  # the ground layer, 1, 3, 6 m above the ground
    assert hs[-1] <= 120.0 + 1e-9 and hs[-1] > 24.0  # the volume reaches above the tallest block
    assert all(round(h, 1) == h for h in hs)
    placement._CACHE.clear()
    again = load_zone(z)  # deterministic: computed again, same heights
    assert again.levels == hs


def test_level_count_and_auto_resolution(tmp_path):
    z = _town_zone(tmp_path, resolution='"auto"', extra="level_count = 5\n")
    zone = load_zone(z)
    assert zone.resolution == 64 and zone.resolution_auto  # 64 m zone at 1 m texels
    assert len(zone.levels) == 5
    assert auto_resolution((-1000, -1000, 1000, 1000)) == 1024  # clamped
    assert auto_resolution((0, 0, 384, 320)) == 512
    assert auto_resolution((0, 0, 10, 10)) == 32


def test_auto_validation_errors(tmp_path):
    z = _town_zone(tmp_path, levels='"automatic"')
    with pytest.raises(AssetError, match="field 'levels': expected an array of heights in metres or \"auto\""):
        load_zone(z)
    z2 = _town_zone(tmp_path / "b", levels="[1.0, 2.0]", extra="level_count = 3\n")
    with pytest.raises(AssetError, match="field 'level_count': only applies to levels = \"auto\""):
        load_zone(z2)
    z3 = _town_zone(tmp_path / "c", extra="level_count = 8\n")
    with pytest.raises(AssetError, match="field 'level_count': 8 is greater than 7"):
        load_zone(z3)
    z4 = _town_zone(tmp_path / "d", resolution='"big"')
    with pytest.raises(AssetError, match=r"field 'resolution': expected an integer \(a power of two\) or \"auto\""):
        load_zone(z4)


def test_no_geometry_gives_an_even_schedule():
    geom = placement.Geometry(np.zeros((0, 3, 3)))
    H = height_field(geom, (0, 0, 10, 10), 16)
    assert not np.isfinite(H).any()


def test_gltf_node_transforms_are_applied(tmp_path):
    import pygltflib

    pos = np.array([(0, 0, 0), (1, 0, 0), (0, 0, 1)], np.float32)
    blob = pos.tobytes()
    g = pygltflib.GLTF2(
        scene=0, scenes=[pygltflib.Scene(nodes=[0])],
        nodes=[pygltflib.Node(children=[1], translation=[10.0, 5.0, 0.0]),
               pygltflib.Node(mesh=0, scale=[2.0, 2.0, 2.0])],
        meshes=[pygltflib.Mesh(primitives=[pygltflib.Primitive(attributes=pygltflib.Attributes(POSITION=0))])],
        accessors=[pygltflib.Accessor(bufferView=0, componentType=pygltflib.FLOAT, count=3, type=pygltflib.VEC3,
                                      min=[0, 0, 0], max=[1, 0, 1])],
        bufferViews=[pygltflib.BufferView(buffer=0, byteOffset=0, byteLength=len(blob))],
        buffers=[pygltflib.Buffer(byteLength=len(blob))])
    g.set_binary_blob(blob)
    p = tmp_path / "t.glb"
    g.save_binary(str(p))
    t = read_triangles([p]).triangles
    np.testing.assert_allclose(t[0], [[10, 5, 0], [12, 5, 0], [10, 5, 2]])
