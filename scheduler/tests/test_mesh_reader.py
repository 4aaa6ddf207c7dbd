"""The one Python glTF / OBJ reader (bakefarm.mesh_reader): it reads what the worker reads, and
placement and the Mitsuba reference both go through it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bakefarm import placement
from bakefarm.mesh_reader import MeshReadError, read_geometry, read_gltf, read_obj
from bakefarm_tools.reference import geometry as reference

CORPUS = Path(__file__).resolve().parents[2] / "fuzz" / "corpus" / "gltf_python"


def _normals(tris: np.ndarray) -> np.ndarray:
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_strips_and_fans_are_triangulated_as_the_worker_does_and_lines_skipped():
    """A strip of 4, a fan of 4, a line strip and a list of 4 (one triangle) over the same four
    vertices: 2 + 2 + 0 + 1 triangles, in gltf_reader.cpp's order (a strip's odd triangle is
    i-1, i-2, i so that it keeps the strip's winding; a fan's triangles all start at vertex 0)."""
    (group,) = read_gltf(CORPUS / "modes-strip-fan-lines-stride.glb")
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]], np.float64)
    expected = [[0, 1, 2], [2, 1, 3], [0, 1, 2], [0, 2, 3], [0, 1, 2]]  # strip, strip, fan, fan, list
    np.testing.assert_array_equal(group.triangles, v[expected])
    np.testing.assert_allclose(_normals(group.triangles[:2]), [[0, -1, 0], [0, -1, 0]], atol=1e-12)


def test_a_mirroring_node_keeps_the_fronts_counter_clockwise():
    source = json.loads((CORPUS / "quad-data-uri.gltf").read_text())
    plain = read_gltf(_write(source, "plain.gltf"))[0].triangles
    source["nodes"][0]["scale"] = [-1.0, 1.0, 1.0]
    mirrored = read_gltf(_write(source, "mirrored.gltf"))[0].triangles
    np.testing.assert_allclose(mirrored[..., 0], -plain[..., [0, 2, 1], 0])  # x mirrored, winding swapped
    np.testing.assert_allclose(_normals(mirrored), _normals(plain))  # the front still faces the same way


def test_a_file_without_a_scene_is_every_mesh_once_untransformed():
    source = json.loads((CORPUS / "quad-data-uri.gltf").read_text())
    plain = read_gltf(_write(source, "plain.gltf"))[0].triangles
    source["nodes"] = [{"mesh": 0, "translation": [5.0, 0.0, 0.0]}]
    del source["scenes"]
    source.pop("scene", None)
    (group,) = read_gltf(_write(source, "noscene.gltf"))
    np.testing.assert_allclose(group.triangles, plain)


@pytest.mark.parametrize("name,where", [
    ("near-accessor-past-buffer.glb", "accessor reaches past the end of its buffer"),
    ("near-index-past-vertices.glb", "index 9 is past the 4 vertices"),
    ("crash-position-not-vec3.gltf", "POSITION must be a float VEC3 accessor"),
])
def test_what_the_worker_refuses_is_refused_naming_the_file_and_element(name, where):
    with pytest.raises(MeshReadError) as info:
        read_gltf(CORPUS / name)
    assert str(info.value).startswith(f"{CORPUS / name}: meshes[0].primitives[0].")
    assert where in info.value.detail


def test_placement_and_the_reference_read_the_same_triangles():
    files = [CORPUS / "example-smallest.glb", CORPUS / "nodes-trs-matrix-mirror.glb", CORPUS / "quad-indices-u8.glb"]
    from_placement = placement.read_triangles(files).triangles
    from_reference = np.concatenate([g.triangles for g in reference.load_geometry(files)])
    from_reader = np.concatenate([g.triangles for g in read_geometry(files)])
    assert len(from_placement) == len(from_reader) > 0
    np.testing.assert_array_equal(from_placement, from_reader)
    np.testing.assert_array_equal(from_reference, from_reader)  # no zero-area triangles to drop here


def test_an_obj_line_that_cannot_be_read_names_the_file_and_line(tmp_path):
    path = tmp_path / "bad.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 0 1\nf 1 2 3\nf 1 2 7\n")
    with pytest.raises(MeshReadError, match=r"bad\.obj: line 5: vertex 7 does not exist \(3 so far\)"):
        read_obj(path)
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 0 1\nf 1 2 3\n")
    (group,) = read_obj(path)
    assert group.triangles.shape == (1, 3, 3)


_tmp: list[Path] = []


@pytest.fixture(autouse=True)
def _scratch(tmp_path):
    _tmp[:] = [tmp_path]


def _write(doc: dict, name: str) -> Path:
    path = _tmp[0] / name
    path.write_text(json.dumps(doc))
    return path
