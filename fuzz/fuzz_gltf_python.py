"""atheris harness: a glTF file (GLB, or .gltf JSON) through the Python geometry readers.

1. ``bakefarm.zones.load_zone`` of a zone listing it with ``levels = "auto"`` (what ``bakefarm
   validate`` runs): the GLB/glTF checks of bakefarm.zones, then bakefarm.placement's height
   field over the one Python reader, bakefarm.mesh_reader (pygltflib). Property: a Zone or AssetError
   naming a file of the zone, never another exception, a hang or unbounded memory.
2. ``bakefarm_tools.reference.geometry.load_geometry`` (the Mitsuba reference, the same reader), for files
   load_zone accepted. Property: triangle groups, or ValueError / NotImplementedError naming the
   file.

    .venv/bin/python fuzz/fuzz_gltf_python.py fuzz/corpus/gltf_python -dict=fuzz/dict/gltf.dict
"""

from __future__ import annotations

import sys

sys.path.insert(0, __import__("os").path.dirname(__file__))
import fixture  # noqa: E402

ZONE_TOML = """resolution = 16
levels = "auto"
level_count = 3
geometry = ["geometry/fz.{ext}"]

[bounds]
x0 = -1.0
z0 = -1.0
x1 = 2.0
z1 = 2.0
"""

_zone = None


def check(data: bytes) -> None:
    global _zone
    from bakefarm import zones
    from bakefarm_tools.reference import geometry as reference

    if _zone is None:
        _zone = fixture.scratch_zone()
    ext = "glb" if data[:4] == b"glTF" else "gltf"
    for old in _zone.glob("geometry/fz.*"):
        old.unlink()
    path = _zone / "geometry" / f"fz.{ext}"
    path.write_bytes(data)
    (_zone / "zone.toml").write_text(ZONE_TOML.format(ext=ext))
    try:
        zone = zones.load_zone(_zone)
    except zones.AssetError as e:
        assert e.path.startswith("zones/fz"), e.path
        return
    assert len(zone.levels) == 3 and list(zone.levels) == sorted(set(zone.levels)), zone.levels
    try:
        reference.load_geometry([path], ignore_textures=True)
    except (ValueError, NotImplementedError) as e:
        assert str(path) in str(e), e


if __name__ == "__main__":
    fixture.main(check, ["bakefarm.zones", "bakefarm.placement", "bakefarm.mesh_reader",
                         "bakefarm_tools.reference.geometry", "pygltflib"])
