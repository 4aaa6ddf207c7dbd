"""Bugs the fuzz harnesses found in the Python parsers (docs/fuzzing.md), one test each.

The inputs are the reproducers committed in fuzz/corpus; tests/test_fuzz_corpus.py also replays
every corpus file through its harness's property.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bakefarm import placement
from bakefarm.vcs import webhooks
from bakefarm_tools.reference import geometry as reference

CORPUS = Path(__file__).resolve().parents[2] / "fuzz" / "corpus"


def test_height_field_of_a_ground_far_larger_than_the_zone_is_the_ground():
    """levels = "auto" on a 3 m zone over the Delft example's 668 m x 468 m ground plane: the
    split loop kept every half of every triangle, outside the bounds too, and doubled them 40
    times (the gltf_python harness hung on its first seed). Now the halves outside are dropped."""
    geom = placement.read_triangles([CORPUS / "gltf_python" / "example-smallest.glb"])
    assert len(geom.triangles) == 2
    H = placement.height_field(geom, (-1.0, -1.0, 2.0, 2.0), grid=16)
    assert H.shape == (16, 16)
    np.testing.assert_allclose(H, -0.85, atol=1e-6)  # the ground plane's height in every cell


def test_height_field_is_unchanged_where_the_geometry_fits_the_bounds():
    """Dropping halves outside the bounds changes nothing inside them: a unit quad at y = 2 in
    4 x 4 m bounds covers exactly the cells under it."""
    quad = np.array([[[0, 2, 0], [1, 2, 1], [1, 2, 0]], [[0, 2, 0], [0, 2, 1], [1, 2, 1]]], np.float64)
    H = placement.height_field(placement.Geometry(quad), (-2.0, -2.0, 2.0, 2.0), grid=8)
    covered = np.isfinite(H)
    assert covered[4:6, 4:6].all() and covered.sum() == 4 + 5  # the 2x2 cells and the edge cells
    np.testing.assert_allclose(H[covered], 2.0)


@pytest.mark.parametrize("name", ["near-accessor-past-buffer.glb", "near-truncated.glb"])
def test_reference_reader_refuses_a_malformed_glb_naming_the_file(name, tmp_path):
    """reference.geometry raised bare numpy / struct errors ("buffer is smaller than requested
    size") that named no file."""
    path = tmp_path / name
    path.write_bytes((CORPUS / "gltf_python" / name).read_bytes())
    with pytest.raises(ValueError, match=f"^{path}: "):
        reference.load_gltf(path)


def test_reference_reader_reads_an_embedded_buffer(tmp_path):
    """zones.py accepts .gltf files with a data: URI buffer; the reference reader looked for a
    file called "data:application/..." (FileNotFoundError)."""
    path = tmp_path / "quad.gltf"
    path.write_bytes((CORPUS / "gltf_python" / "quad-data-uri.gltf").read_bytes())
    (group,) = reference.load_gltf(path)
    assert group.triangles.shape == (2, 3, 3)


def _auto_levels_zone(root: Path, geometry: Path) -> Path:
    zone = root / "zones" / "fz"
    (zone / "geometry").mkdir(parents=True)
    (zone / "geometry" / geometry.name).write_bytes(geometry.read_bytes())
    (zone / "zone.toml").write_text(f"""resolution = 16
levels = "auto"
level_count = 3
geometry = ["geometry/{geometry.name}"]

[bounds]
x0 = -1.0
z0 = -1.0
x1 = 2.0
z1 = 2.0
""")
    return zone


def test_auto_levels_refuses_geometry_it_cannot_read_as_an_asset_error(tmp_path):
    """A POSITION accessor of type SCALAR passes zones.py's glTF checks; placement's reader then
    raised numpy's "matmul: Input operand 1 has a mismatch" out of load_zone (the gltf_python
    harness, after 16 executions)."""
    from bakefarm import zones

    zone = _auto_levels_zone(tmp_path, CORPUS / "gltf_python" / "crash-position-not-vec3.gltf")
    with pytest.raises(zones.AssetError) as info:
        zones.load_zone(zone)
    assert info.value.path == "zones/fz/geometry/crash-position-not-vec3.gltf"
    assert info.value.field == "geometry"
    assert "POSITION must be a float VEC3 accessor" in info.value.why


def test_auto_levels_refuses_a_node_cycle(tmp_path):
    """A node that is its own child: the stack walk of placement's reader never ended."""
    from bakefarm import zones

    source = json.loads((CORPUS / "gltf_python" / "quad-data-uri.gltf").read_text())
    source["nodes"] = [{"mesh": 0, "children": [0]}]
    cyclic = tmp_path / "cycle.gltf"
    cyclic.write_text(json.dumps(source))
    zone = _auto_levels_zone(tmp_path, cyclic)
    with pytest.raises(zones.AssetError, match="node hierarchy deeper than 64"):
        zones.load_zone(zone)


@pytest.mark.parametrize("provider,event", [("github", "push"), ("gitea", "push"), ("gitlab", "Push Hook")])
@pytest.mark.parametrize("body", [b'{"repository": [{"distinct": true}]}', b'{"repository": "x"}',
                                  b'{"object_kind": "push", "project": 5}'])
def test_push_payload_whose_repository_is_not_an_object_is_a_value_error(provider, event, body):
    """``"repository": [...]`` in a signed hook raised AttributeError ('list' object has no
    attribute 'get'), a 500 from the router; now ValueError, which the router answers with 400
    (the webhook harness, fuzz/corpus/webhook/crash-repository-is-a-list.txt)."""
    header = {"github": "X-GitHub-Event", "gitea": "X-Gitea-Event", "gitlab": "X-Gitlab-Event"}[provider]
    if provider != "gitlab" and b"project" in body:
        ev = webhooks.parse_push(provider, {header: event}, body)  # GitHub/Gitea have no "project"
        assert ev.repo_names == []
        return
    with pytest.raises(ValueError, match="is not a JSON object"):
        webhooks.parse_push(provider, {header: event}, body)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy, on the 1e38 m heights
def test_auto_levels_from_absurd_geometry_heights_are_refused(tmp_path):
    """One vertex at y = -1.4e38 (finite float32): placement put all three levels at -1.4e38
    (ground + 1 m rounds to the ground), and load_zone returned them although written levels
    must strictly increase within +-100 km (the gltf_python harness, 2,519 executions)."""
    from bakefarm import zones

    zone = _auto_levels_zone(tmp_path, CORPUS / "gltf_python" / "crash-vertex-at-1e38.glb")
    with pytest.raises(zones.AssetError) as info:
        zones.load_zone(zone)
    assert info.value.path == "zones/fz/zone.toml" and info.value.field == "levels"
    assert "levels must increase and lie within +-100000 m" in info.value.why
