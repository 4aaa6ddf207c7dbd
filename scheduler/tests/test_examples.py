"""Tests of the example asset repository (bakefarm_tools.examples)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from bakefarm.estimators import FINAL_SAMPLES
from bakefarm_tools import examples

PROCEDURAL = ("harbour", "oldtown", "downtown")
NAME_RE = re.compile(r"^[a-z0-9][a-z0-9_-]{0,63}$")
HAVE_DELFT = examples.DEFAULT_DELFT_SOURCE.is_file() and importlib.util.find_spec("cjio") is not None


@pytest.fixture
def needs_delft():
    """The Delft CityJSON beside the project (../shared/scenes) and cjio (make setup installs it)."""
    if not HAVE_DELFT:
        pytest.fail(f"Delft CityJSON ({examples.DEFAULT_DELFT_SOURCE}) or cjio missing: make setup installs cjio")


# --------------------------------------------------------------------------- helpers


def tree_digest(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def read_glb(path: Path):
    """[(material, positions, normals, triangles)] per primitive, plus the GLTF2 object."""
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()

    def acc(i, dtype, width):
        a = g.accessors[i]
        v = g.bufferViews[a.bufferView]
        off = (v.byteOffset or 0) + (a.byteOffset or 0)
        arr = np.frombuffer(blob, dtype=dtype, count=a.count * width, offset=off)
        return arr.reshape(a.count, width) if width > 1 else arr, a

    prims = []
    for mesh in g.meshes:
        for p in mesh.primitives:
            assert p.mode in (None, pygltflib.TRIANGLES)
            pos, apos = acc(p.attributes.POSITION, "<f4", 3)
            nrm, _ = acc(p.attributes.NORMAL, "<f4", 3)
            idx, aidx = acc(p.indices, "<u4", 1)
            assert aidx.componentType == pygltflib.UNSIGNED_INT
            assert apos.min is not None and apos.max is not None
            np.testing.assert_array_equal(np.asarray(apos.min, np.float32), pos.min(axis=0))
            np.testing.assert_array_equal(np.asarray(apos.max, np.float32), pos.max(axis=0))
            prims.append((g.materials[p.material], pos, nrm, idx.reshape(-1, 3)))
    return prims, g


def weld(pos: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Triangle indices into unique positions."""
    _, inv = np.unique(pos, axis=0, return_inverse=True)
    return inv.reshape(-1)[tri]


def geometric_normals(pos, tri):
    P = pos.astype(np.float64)[tri]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True), P


def components(tri: np.ndarray, nverts: int) -> np.ndarray:
    """Connected component id per triangle (union-find over shared vertices)."""
    parent = np.arange(nverts)

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b, c in tri.tolist():
        ra, rb, rc = find(a), find(b), find(c)
        parent[rb] = ra
        parent[find(rc)] = ra
    roots = np.array([find(v) for v in range(nverts)])
    return roots[tri[:, 0]]


def ray_parity_inside(points: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Point-in-closed-mesh by counting crossings of a skewed ray (Moller-Trumbore)."""
    d = np.array([0.0123, 1.0, 0.0371])
    d /= np.linalg.norm(d)
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    h = np.cross(d, e2)
    a = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(a) > 1e-12
    f = np.where(ok, 1.0 / np.where(ok, a, 1.0), 0.0)
    out = []
    for o in points:
        s = o - P[:, 0]
        u = f * np.einsum("ij,ij->i", s, h)
        q = np.cross(s, e1)
        v = f * (q @ d)
        t = f * np.einsum("ij,ij->i", e2, q)
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        out.append(int(hit.sum()) % 2 == 1)
    return np.array(out)


def lights(zone_dir: Path) -> np.ndarray:
    night = tomllib.loads((zone_dir / "lighting" / "night.toml").read_text())
    pts = [light["position"] for light in night.get("point_lights", []) + night.get("spot_lights", [])]
    return np.asarray(pts, dtype=np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    root = tmp_path_factory.mktemp("examples")
    src = examples.DEFAULT_DELFT_SOURCE if HAVE_DELFT else root / "no-such-delft.json"
    with pytest.warns() if not HAVE_DELFT else _nullcontext():
        names = examples.create_examples(root, src)
    return root, names


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


# --------------------------------------------------------------------------- tests


def test_zone_names(repo):
    root, names = repo
    for z in PROCEDURAL:
        assert z in names
    assert ("delft" in names) == HAVE_DELFT
    assert len(set(names)) == len(names)
    for z in names:
        assert NAME_RE.match(z)
    assert sorted(p.name for p in (root / "zones").iterdir()) == sorted(names)


def test_deterministic(repo, tmp_path):
    root, _ = repo
    src = examples.DEFAULT_DELFT_SOURCE if HAVE_DELFT else tmp_path / "missing.json"
    with pytest.warns() if not HAVE_DELFT else _nullcontext():
        examples.create_examples(tmp_path / "again", src)
    assert tree_digest(root) == tree_digest(tmp_path / "again")
    # cjio patches the json module on import; the examples code must have undone it
    assert json.dumps(0.1) == "0.1"


def test_required_files(repo):
    root, names = repo
    for z in names:
        zd = root / "zones" / z
        zone = tomllib.loads((zd / "zone.toml").read_text())
        assert zone["resolution"] == 512
        assert zone["levels"] == [1, 3, 6, 10, 16, 25, 40, 70, 120]
        b = zone["bounds"]
        assert b["x1"] > b["x0"] and b["z1"] > b["z0"]
        assert 200 <= b["x1"] - b["x0"] <= 600 and 200 <= b["z1"] - b["z0"] <= 600
        assert zone["quality"]["preview"]["samples"] == 16
        assert zone["quality"]["final"]["samples"] == FINAL_SAMPLES  # bakefarm.estimators: from the chart
        assert set(zone) <= {"resolution", "levels", "geometry", "bounds", "datum", "bake", "quality"}
        geo = zone["geometry"]
        assert geo and all((zd / g).is_file() and g.endswith(".glb") for g in geo)
        assert sorted(p.name for p in (zd / "geometry").iterdir()) == sorted(Path(g).name for g in geo)
        for tod in ("dawn", "noon", "night"):
            lt = tomllib.loads((zd / "lighting" / f"{tod}.toml").read_text())
            assert lt["sky"]["type"] in ("constant", "gradient")
            if tod == "night":
                assert "sun" not in lt
                assert len(lt["point_lights"]) >= 3 and len(lt["spot_lights"]) >= 2
            else:
                assert "sun" in lt and not lt.get("point_lights") and not lt.get("spot_lights")
        dawn = tomllib.loads((zd / "lighting" / "dawn.toml").read_text())
        noon = tomllib.loads((zd / "lighting" / "noon.toml").read_text())
        assert 5 <= dawn["sun"]["elevation"] <= 12
        assert noon["sun"]["elevation"] >= 45
        assert dawn["sky"]["type"] == noon["sky"]["type"] == "gradient"


def test_glb_loads_finite(repo):
    root, names = repo
    for z in names:
        for glb in sorted((root / "zones" / z / "geometry").glob("*.glb")):
            prims, g = read_glb(glb)
            assert prims, glb
            for mat, pos, nrm, tri in prims:
                assert np.isfinite(pos).all() and np.isfinite(nrm).all()
                assert tri.max() < len(pos)
                np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-5)
                gn, _ = geometric_normals(pos, tri)
                # stored (flat) normals agree with the winding: front faces are CCW
                assert (np.einsum("ij,ij->i", gn, nrm[tri[:, 0]]) > 0.99).all(), (glb, mat.name)
                assert np.abs(pos).max() < 2000
                base = mat.pbrMetallicRoughness.baseColorFactor
                assert all(0.2 <= c <= 0.7 for c in base[:3]), (glb, mat.name, base)
                if mat.extensions and "KHR_materials_emissive_strength" in mat.extensions:
                    s = mat.extensions["KHR_materials_emissive_strength"]["emissiveStrength"]
                    radiance = max(mat.emissiveFactor) * s
                    assert 5.0 <= radiance <= 50.0, (glb, mat.name)
                    assert "KHR_materials_emissive_strength" in g.extensionsUsed


@pytest.mark.parametrize("zone", PROCEDURAL)
def test_procedural_solids_closed(repo, zone):
    """Every solid: each edge shared by exactly two triangles, in opposite directions;
    each connected solid has positive volume (faces point outward)."""
    root, _ = repo
    for name in ("buildings.glb", "signs.glb"):
        prims, _ = read_glb(root / "zones" / zone / "geometry" / name)
        for mat, pos, _nrm, tri in prims:
            w = weld(pos, tri)
            directed = np.concatenate([w[:, [0, 1]], w[:, [1, 2]], w[:, [2, 0]]])
            und, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
            assert (counts == 2).all(), f"{zone}/{name}/{mat.name}: {np.sum(counts != 2)} open or shared edges"
            _, dcounts = np.unique(directed, axis=0, return_counts=True)
            assert (dcounts == 1).all(), f"{zone}/{name}/{mat.name}: inconsistent winding"
            comp = components(w, int(w.max()) + 1)
            P = pos.astype(np.float64)[tri]
            vol = np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])) / 6.0
            per = np.bincount(np.unique(comp, return_inverse=True)[1].reshape(-1), weights=vol)
            assert (per > 0).all(), f"{zone}/{name}/{mat.name}: inward-facing solid"


@pytest.mark.parametrize("zone", PROCEDURAL)
def test_procedural_ground_and_content(repo, zone):
    root, _ = repo
    zd = root / "zones" / zone
    zone_toml = tomllib.loads((zd / "zone.toml").read_text())
    b = zone_toml["bounds"]
    prims, _ = read_glb(zd / "geometry" / "ground.glb")
    pos = np.concatenate([p[1] for p in prims])
    offsets = np.cumsum([0] + [len(p[1]) for p in prims[:-1]])
    tri = np.concatenate([p[3] + off for p, off in zip(prims, offsets, strict=True)])
    gn, P = geometric_normals(pos, tri)
    assert (gn[:, 1] > 0.999).all()  # single-sided, facing up
    assert np.all(pos[:, 1] == 0.0)
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    assert lo[0] < b["x0"] - 10 and hi[0] > b["x1"] + 10 and lo[2] < b["z0"] - 10 and hi[2] > b["z1"] + 10
    area = 0.5 * np.abs(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])[:, 1]).sum()
    assert area == pytest.approx((hi[0] - lo[0]) * (hi[2] - lo[2]), rel=1e-9)  # no holes, no overlaps
    # no cracks: edges used once lie on the outer rectangle
    w = weld(pos, tri)
    e = np.sort(np.concatenate([w[:, [0, 1]], w[:, [1, 2]], w[:, [2, 0]]]), axis=1)
    und, counts = np.unique(e, axis=0, return_counts=True)
    assert set(counts.tolist()) <= {1, 2}
    up = np.unique(pos, axis=0)
    for a, c in und[counts == 1]:
        pa, pc = up[a], up[c]
        assert (pa[0] == pc[0] and pa[0] in (lo[0], hi[0])) or (pa[2] == pc[2] and pa[2] in (lo[2], hi[2]))

    # buildings: mixed heights, tall in downtown, emissive signs present, solids below ground
    bprims, _ = read_glb(zd / "geometry" / "buildings.glb")
    bpos = np.concatenate([p[1] for p in bprims])
    top = bpos[:, 1].max()
    assert bpos[:, 1].min() < 0.0
    if zone == "downtown":
        assert 100.0 <= top <= 125.0
    else:
        assert 30.0 <= top <= 125.0
    sprims, _ = read_glb(zd / "geometry" / "signs.glb")
    assert all(p[0].extensions.get("KHR_materials_emissive_strength") for p in sprims)
    assert sum(len(p[3]) for p in sprims) >= 8 * 12
    ntri = sum(len(p[3]) for p in bprims + sprims + prims)
    assert 1500 <= ntri <= 60000

    # every local light is outside every solid
    L = lights(zd)
    allP = []
    for _mat, pos_, _nrm, tri_ in bprims + sprims:
        allP.append(pos_.astype(np.float64)[tri_])
    inside = ray_parity_inside(L, np.concatenate(allP))
    assert not inside.any(), L[inside]


@pytest.mark.usefixtures("needs_delft")
def test_delft(repo):
    root, names = repo
    zd = root / "zones" / "delft"
    zone = tomllib.loads((zd / "zone.toml").read_text())
    assert zone["datum"]["crs"] == "EPSG:7415"
    ox, oy, oh = zone["datum"]["origin"]
    assert 84600 < ox < 85200 and 447400 < oy < 447800 and -2 < oh < 2
    assert (zd / "README.md").is_file() and (zd / "LICENSE_cjio_code").is_file()
    assert "licen" in (zd / "README.md").read_text().lower()

    prims, _ = read_glb(zd / "geometry" / "buildings.glb")
    (mat, pos, nrm, tri), = prims
    gn, P = geometric_normals(pos, tri)
    # a horizontal triangle is a roof if just above it is outside the solids (a floor
    # has its building above it); roofs must face up, floors down
    flat = np.abs(gn[:, 1]) > 0.9
    above = P[flat].mean(axis=1) + np.array([0.0, 0.05, 0.0])
    roof = ~ray_parity_inside(above, P)
    assert roof.sum() > 1000 and (~roof).sum() > 160
    assert (gn[flat][roof, 1] > 0).all(), "Delft roofs must face up"
    assert (gn[flat][~roof, 1] < 0).all(), "Delft floors must face down"
    assert (np.einsum("ij,ij->i", gn, nrm[tri[:, 0]]) > 0.99).all()
    # closed solids (floors added): every edge used an even number of times, balanced
    w = weld(pos, tri)
    directed = np.concatenate([w[:, [0, 1]], w[:, [1, 2]], w[:, [2, 0]]])
    key = directed[:, 0] * (w.max() + 1) + directed[:, 1]
    rkey = directed[:, 1] * (w.max() + 1) + directed[:, 0]
    fwd = dict(zip(*np.unique(key, return_counts=True), strict=True))
    bwd = dict(zip(*np.unique(rkey, return_counts=True), strict=True))
    assert fwd == bwd
    vol = np.einsum("ij,ij->i", P[:, 0], np.cross(P[:, 1], P[:, 2])).sum() / 6.0
    assert vol > 1e4  # m^3, outward overall

    # terrain: a 2.5D sheet, nothing faces down; ground plane below it
    tprims, _ = read_glb(zd / "geometry" / "terrain.glb")
    for mat, tpos, _tnrm, ttri in tprims:
        tgn, _ = geometric_normals(tpos, ttri)
        assert (tgn[:, 1] > -0.1).all(), mat.name
    (g,), _ = read_glb(zd / "geometry" / "ground.glb")
    gpos = g[1]
    gy = float(gpos[:, 1].max())
    assert gpos[:, 1].min() == gy and gy <= min(p[1][:, 1].min() for p in tprims)
    # terrain + skirt: open edges only on the ground plane, along building walls or vertical;
    # winding consistent (an edge shared by two triangles is traversed both ways)
    tpos = np.concatenate([p[1] for p in tprims])
    toffsets = np.cumsum([0] + [len(p[1]) for p in tprims[:-1]])
    ttri = np.concatenate([p[3] + o for p, o in zip(tprims, toffsets, strict=True)])
    allv = np.concatenate([tpos, pos])
    uv, inv = np.unique(allv, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    Tw, Bw = inv[ttri], inv[tri + len(tpos)]
    d = np.concatenate([Tw[:, [0, 1]], Tw[:, [1, 2]], Tw[:, [2, 0]]])
    und, ucnt = np.unique(np.sort(d, axis=1), axis=0, return_counts=True)
    open_e = und[ucnt == 1]
    bset = set(map(tuple, np.sort(np.concatenate([Bw[:, [0, 1]], Bw[:, [1, 2]], Bw[:, [2, 0]]]), axis=1).tolist()))
    for a, c in open_e.tolist():
        pa, pc = uv[a], uv[c]
        assert ((pa[1] == gy and pc[1] == gy) or (a, c) in bset
                or np.hypot(pa[0] - pc[0], pa[2] - pc[2]) < 1e-3), (pa, pc)
    _, dcnt = np.unique(d, axis=0, return_counts=True)
    assert (dcnt > 1).sum() < 0.005 * len(Tw)
    b = zone["bounds"]
    assert gpos[:, 0].min() < b["x0"] and gpos[:, 0].max() > b["x1"]
    # the bounds cover the footprint
    allpos = np.concatenate([pos] + [p[1] for p in tprims])
    assert allpos[:, 0].min() >= b["x0"] and allpos[:, 0].max() <= b["x1"]
    assert allpos[:, 2].min() >= b["z0"] and allpos[:, 2].max() <= b["z1"]
    # night lights are outside the buildings
    L = lights(zd)
    assert len(L) >= 5
    assert not ray_parity_inside(L, P).any()


def test_missing_delft_source_is_skipped(tmp_path):
    with pytest.warns(UserWarning, match="delft"):
        names = examples.create_examples(tmp_path, tmp_path / "nope.json")
    assert names == list(PROCEDURAL) or sorted(names) == sorted(PROCEDURAL)
    assert not (tmp_path / "zones" / "delft").exists()


def test_validates_with_zones_module(repo):
    """Cross-check with the asset validator."""
    from bakefarm import zones
    load_zone, load_lighting = zones.load_zone, zones.load_lighting
    root, names = repo
    for z in names:
        zone = load_zone(root / "zones" / z)
        for tod in ("dawn", "noon", "night"):
            load_lighting(zone, tod)
