"""bakefarm.texture (assembly, KTX2 export) and bakefarm.sampler (the runtime lookup)."""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
import subprocess

import numpy as np
import OpenImageIO as oiio
import pytest
import texkit

from bakefarm.cli import main
from bakefarm.sampler import ZoneTexture, bilinear, lod_from_height
from bakefarm.slices import read_slice_exr, write_slice_exr
from bakefarm.texture import (
    TextureError,
    assemble,
    export_ktx2,
    ktx2_tool_dir,
    read_description,
    read_texture_levels,
)


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """Synthetic slices (32x32, levels 1, 3, 6 m) assembled once."""
    tmp = tmp_path_factory.mktemp("tex")
    src = texkit.make_bake_dir(tmp)
    res = assemble(src, tmp / "tex", previews=False)
    return src, res


def _sha(p):
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _halves(path, k, channels):
    inp = oiio.ImageInput.open(str(path))
    try:
        assert inp.seek_subimage(0, k)
        s = inp.spec()
        px = inp.read_image(0, k, 0, s.nchannels, oiio.HALF)
        return np.asarray(px).reshape(s.height, s.width, s.nchannels)[:, :, :channels]
    finally:
        inp.close()


# --------------------------------------------------------------------------- assembly


def test_oiiotool_lists_the_full_chain(baked):
    _, res = baked
    if shutil.which("oiiotool") is None:
        pytest.fail("oiiotool is missing: apt-get install openimageio-tools (make setup does)")
    info = subprocess.run(["oiiotool", "--info", "-v", str(res.textures["irradiance"])],
                          capture_output=True, text=True, check=True).stdout
    assert "MIP-map levels: 32x32 16x16 8x8 4x4 2x2 1x1" in info
    assert "channel list: R, G, B, A" in info and "half" in info
    assert 'textureformat: "Plain Texture"' in info
    assert "bakefarm:levels: 1, 3, 6" in info
    ao = subprocess.run(["oiiotool", "--info", "-v", str(res.textures["ao"])],
                        capture_output=True, text=True, check=True).stdout
    assert "MIP-map levels: 32x32 16x16 8x8 4x4 2x2 1x1" in ao and "channel list: Y" in ao
    h = subprocess.run(["oiiotool", "--info", "-v", str(res.textures["height"])],
                       capture_output=True, text=True, check=True).stdout
    assert "MIP-map" not in h and "float" in h


def test_levels_round_trip_bit_for_bit(baked):
    src, res = baked
    for k in range(3):
        sl = read_slice_exr(src / "slices" / f"irradiance_L{k}.exr")
        tex = _halves(res.textures["irradiance"], k, 4)
        want = np.concatenate([sl.values, sl.valid[:, :, None]], axis=2).astype(np.float16)
        assert np.array_equal(tex.view(np.uint16), want.view(np.uint16)), f"irradiance level {k}"
        ao = read_slice_exr(src / "slices" / f"ao_L{k}.exr")
        assert np.array_equal(_halves(res.textures["ao"], k, 1).view(np.uint16),
                              ao.values.astype(np.float16).view(np.uint16)), f"ao level {k}"
    hl, _, _ = read_texture_levels(res.textures["height"])
    assert len(hl) == 1
    h = read_slice_exr(src / "slices" / "height_L0.exr")
    assert np.array_equal(hl[0].view(np.uint32), h.values.view(np.uint32))


def test_padding_levels_are_box_filtered_copies_of_the_last_level(baked):
    _, res = baked
    levels, _, _ = read_texture_levels(res.textures["irradiance"])
    assert [lv.shape[0] for lv in levels] == [32, 16, 8, 4, 2, 1]
    for k in range(3, 6):
        prev = levels[k - 1].astype(np.float64)
        s = prev.shape[0] // 2
        box = prev.reshape(s, 2, s, 2, 4).mean(axis=(1, 3))
        np.testing.assert_allclose(levels[k], box, rtol=2e-3, atol=1e-3)  # one half rounding each


def test_metadata_round_trips(baked):
    src, res = baked
    m = json.loads((src / "manifest.json").read_text())
    d = read_description(res.textures["irradiance"])
    assert d == res.descriptions["irradiance"]
    assert d["schema"] == "bakefarm.texture/1"
    assert d["zone"] == "harbour" and d["tod"] == "noon" and d["product"] == "irradiance"
    assert d["bounds"] == m["bounds"] and d["levels"] == [1.0, 3.0, 6.0] and d["num_levels"] == 3
    assert d["datum"] == {"crs": "EPSG:7415", "origin": [84600.0, 447000.0, 0.0]}
    assert d["components"] == ["sky", "emission", "interreflection"]
    assert d["samples"] == 4 and d["seed"] == "7" and d["baker_version"] == "test-1"
    assert d["inputs"] == m["inputs"] and d["input_hash"] == m["input_hash"]
    # geometry-only products carry only the geometry hashes
    a = read_description(res.textures["ao"])
    assert a["tod"] is None and "lighting" not in a["input_hash"]
    assert not any(k.startswith("lighting/") for k in a["inputs"])
    # typed header attributes for tools and engines
    spec = oiio.ImageInput.open(str(res.textures["irradiance"])).spec()
    assert list(spec.getattribute("bakefarm:levels")) == [1.0, 3.0, 6.0]
    assert list(spec.getattribute("bakefarm:bounds")) == [-16.0, -16.0, 16.0, 16.0]
    assert spec.getattribute("bakefarm:zone") == "harbour"
    assert spec.getattribute("bakefarm:input_hash:geometry") == "g" * 64
    assert spec.getattribute("bakefarm:datum_crs") == "EPSG:7415"
    assert spec.getattribute("DateTime") is None


def test_geometry_products_leave_out_the_irradiance_estimator_settings(tmp_path):
    """A local bake of all products at final quality has the irradiance estimator's settings in
    its manifest; ao and height do not depend on them, so their textures must describe themselves
    as the farm's one-product bakes do (same header bytes)."""
    src = texkit.make_bake_dir(tmp_path)
    m = json.loads((src / "manifest.json").read_text())
    m["settings"].update(target_rel_error=0.01, min_samples=256, check_steps=2, level_targets=[0.01, 0.007, 0.005])
    (src / "manifest.json").write_text(json.dumps(m))
    res = assemble(src, tmp_path / "tex", previews=False)
    assert read_description(res.textures["irradiance"])["settings"]["level_targets"] == [0.01, 0.007, 0.005]
    for product in ("ao", "height"):
        settings = read_description(res.textures[product])["settings"]
        assert not {"target_rel_error", "min_samples", "check_steps", "level_targets"} & settings.keys(), product
        assert settings["ao_radius"] == 5.0


def test_assembly_is_deterministic(baked, tmp_path):
    src, res = baked
    again = assemble(src, tmp_path / "again", previews=False)
    for product, p in res.textures.items():
        assert _sha(p) == _sha(again.textures[product]), product


def test_manifest_lists_the_textures(baked):
    _, res = baked
    m = json.loads(res.manifest.read_text())
    assert {t["path"] for t in m["textures"]} == {"irradiance.exr", "ao.exr", "height.exr"}
    for t in m["textures"]:
        assert t["sha256"] == _sha(res.out_dir / t["path"])


def test_previews_contact_sheet_and_section(tmp_path):
    src = texkit.make_bake_dir(tmp_path)
    res = assemble(src, tmp_path / "tex")
    names = sorted(p.name for p in res.previews)
    assert names == ["ao_contact.png", "height_contact.png", "irradiance_contact.png",
                     "irradiance_section.png"]
    for p in res.previews:
        spec = oiio.ImageInput.open(str(p)).spec()
        assert spec.width > 300 and spec.height > 200
    again = assemble(src, tmp_path / "tex2")
    assert [_sha(p) for p in res.previews] == [_sha(p) for p in again.previews]


# --------------------------------------------------------------------------- bad input


def _assemble_error(src, tmp_path, capsys):
    rc = main(["assemble", str(src), "--out", str(tmp_path / "o"), "--no-previews"])
    err = capsys.readouterr().err
    assert rc == 2, err
    return err


def test_missing_level_fails_clearly(tmp_path, capsys):
    src = texkit.make_bake_dir(tmp_path)
    (src / "slices" / "irradiance_L1.exr").unlink()
    err = _assemble_error(src, tmp_path, capsys)
    assert "irradiance level L1 missing" in err and "found L0, L2" in err


def test_mismatched_size_fails_clearly(tmp_path, capsys):
    src = texkit.make_bake_dir(tmp_path)
    bad = read_slice_exr(src / "slices" / "ao_L1.exr")
    small = read_slice_exr(src / "slices" / "ao_L2.exr")
    small.level = 1
    attrs = dict(bad.attrs)
    write_slice_exr(src / "slices" / "ao_L1.exr", small, attrs)
    err = _assemble_error(src, tmp_path, capsys)
    assert "slices/ao_L1.exr: is 8x8, but level 1 of a 32x32 texture must be 16x16" in err


def test_slice_of_another_zone_fails_clearly(tmp_path, capsys):
    src = texkit.make_bake_dir(tmp_path)
    other = texkit.make_bake_dir(tmp_path, name="oldtown")
    shutil.copy(other / "slices" / "irradiance_L2.exr", src / "slices" / "irradiance_L2.exr")
    err = _assemble_error(src, tmp_path, capsys)
    assert "irradiance_L2.exr: slice of zone 'oldtown'" in err and "'harbour'" in err


def test_manifest_of_another_zone_fails(tmp_path, capsys):
    src = texkit.make_bake_dir(tmp_path)
    m = json.loads((src / "manifest.json").read_text())
    m["zone"] = "oldtown"
    (src / "manifest.json").write_text(json.dumps(m))
    err = _assemble_error(src, tmp_path, capsys)
    assert "zone 'harbour'" in err and "'oldtown'" in err


def test_no_slices_and_no_manifest(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert "no manifest.json" in _assemble_error(tmp_path / "empty", tmp_path, capsys)
    src = texkit.make_bake_dir(tmp_path)
    for p in (src / "slices").iterdir():
        p.unlink()
    assert "no slices" in _assemble_error(src, tmp_path, capsys)


def test_cli_assemble(tmp_path, capsys):
    src = texkit.make_bake_dir(tmp_path)
    assert main(["assemble", str(src / "slices"), "--out", str(tmp_path / "o"), "--no-previews"]) == 0
    out = capsys.readouterr().out
    assert "irradiance:" in out and "(3 levels" in out and "height:" in out
    assert (tmp_path / "o" / "manifest.json").is_file()


# --------------------------------------------------------------------------- sampler


def test_lod_mapping():
    h = [1.0, 3.0, 6.0, 10.0]
    y = np.array([-5.0, 1.0, 2.0, 3.0, 4.5, 6.0, 8.0, 10.0, 50.0])
    np.testing.assert_allclose(lod_from_height(y, h), [0, 0, 0.5, 1, 1.5, 2, 2.5, 3, 3])
    assert lod_from_height([5.0], [2.0]).tolist() == [0.0]


def test_sampler_returns_slice_texels_at_level_heights(baked):
    src, res = baked
    tex = ZoneTexture.open(res.textures["irradiance"])
    x0, z0, x1, z1 = tex.bounds
    for k, h in enumerate(tex.heights):
        sl = read_slice_exr(src / "slices" / f"irradiance_L{k}.exr")
        s = sl.size
        iy, ix = np.mgrid[0:s, 0:s]
        x = x0 + (ix.ravel() + 0.5) * (x1 - x0) / s
        z = z0 + (iy.ravel() + 0.5) * (z1 - z0) / s
        vals, lod = tex.sample(np.c_[x, np.full(x.size, h), z])
        assert np.all(lod == k)
        np.testing.assert_array_equal(vals[:, :3].astype(np.float32), sl.values.reshape(-1, 3))
        np.testing.assert_array_equal(vals[:, 3].astype(np.float32), sl.valid.ravel())


def test_sampler_is_continuous_in_height(baked):
    _, res = baked
    tex = ZoneTexture.open(res.textures["irradiance"])
    rng = np.random.default_rng(3)
    xz = rng.uniform(-16, 16, (50, 2))
    ys = np.linspace(-2.0, 9.0, 2201)  # 5 mm steps through every level height
    scale = max(float(np.abs(lv[..., :3]).max()) for lv in tex.levels)
    for x, z in xz:
        v, _ = tex.sample(np.c_[np.full(ys.size, x), ys, np.full(ys.size, z)])
        jump = np.abs(np.diff(v[:, :3], axis=0)).max()
        # a step of dy changes lod by at most dy / (h_{k+1} - h_k) = 0.005 / 2
        assert jump <= 0.0026 * scale, (x, z, jump)


def test_sampler_clamps_at_borders(baked):
    _, res = baked
    tex = ZoneTexture.open(res.textures["irradiance"])
    l0 = tex.levels[0]
    v, _ = tex.sample([[-1000.0, 1.0, -1000.0], [1000.0, 1.0, 1000.0], [1000.0, 1.0, -1000.0]])
    np.testing.assert_array_equal(v[0].astype(np.float32), l0[0, 0])
    np.testing.assert_array_equal(v[1].astype(np.float32), l0[-1, -1])
    np.testing.assert_array_equal(v[2].astype(np.float32), l0[0, -1])  # row 0 = z0, column 31 = x1
    # along the border only the edge row contributes
    edge = bilinear(l0, np.array([0.3]), np.array([-0.2]))
    np.testing.assert_allclose(edge, bilinear(l0, np.array([0.3]), np.array([0.0])))


def test_sampler_refuses_a_texture_without_metadata(baked, capsys):
    src, _ = baked
    with pytest.raises(TextureError, match="not a bakefarm texture: no bakefarm:description"):
        ZoneTexture.open(src / "slices" / "irradiance_L0.exr")
    assert main(["sample", str(src / "slices" / "irradiance_L0.exr"), "0", "1", "0"]) == 2
    assert "not a bakefarm texture" in capsys.readouterr().err


def test_cli_sample_point_and_points_file(baked, tmp_path, capsys):
    _, res = baked
    tex = ZoneTexture.open(res.textures["irradiance"])
    assert main(["sample", str(res.textures["irradiance"]), "1.5", "2.0", "-3.25"]) == 0
    line = capsys.readouterr().out.strip()
    v, lod = tex.sample([[1.5, 2.0, -3.25]])
    assert line.startswith(f"R={v[0, 0]:.6g} ") and line.endswith("lod=0.5")
    pts = tmp_path / "pts.txt"
    pts.write_text("# x y z\n0 1 0\n1.5, 2.0, -3.25\n\n-40 500 40\n")
    assert main(["sample", str(res.textures["irradiance"]), "--points", str(pts)]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("#")]
    assert len(rows) == 3
    assert rows[2].split()[-1] == "2"  # above the top level: lod N-1
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2\n")
    assert main(["sample", str(res.textures["irradiance"]), "--points", str(bad)]) == 2
    assert "expected 3 numbers" in capsys.readouterr().err


def test_sampler_matches_openimageio_texture_system(baked):
    """OIIO's trilinear MIP lookup on the same file, where the two are comparable: OIIO picks
    the levels from the filter width w (in texels of level 0) and blends linearly in w, so
    lod = k + f corresponds to w = 2^k (1 + f); clamp wrap = clamp to edge."""
    _, res = baked
    path = str(res.textures["irradiance"])
    tex = ZoneTexture.open(path)
    ts = oiio.TextureSystem(shared=False)
    opt = oiio.TextureOpt()
    opt.mipmode = oiio.MipMode.Trilinear
    opt.interpmode = oiio.InterpMode.Bilinear
    opt.swrap = opt.twrap = oiio.Wrap.Clamp
    rng = np.random.default_rng(5)
    n = 400
    pts = np.c_[rng.uniform(-18, 18, n), rng.uniform(0.0, 7.0, n), rng.uniform(-18, 18, n)]
    ours, lods = tex.sample(pts)
    u, v = tex.uv(pts[:, 0], pts[:, 2])
    R = tex.levels[0].shape[0]
    scale = float(np.abs(ours).max())
    worst = 0.0
    for i in range(n):
        k = min(int(np.floor(lods[i])), tex.num_levels - 1)
        f = lods[i] - k
        w = (2.0 ** k) * (1.0 + f) / R
        got = np.array(ts.texture(path, opt, float(u[i]), float(v[i]), w, 0.0, 0.0, w, 4))
        worst = max(worst, float(np.abs(got - ours[i]).max()))
    assert worst <= 2e-5 * scale, worst


# --------------------------------------------------------------------------- KTX2


def _parse_ktx2(data: bytes):
    """Independent reading of the KTX2 header, level index and key/value data (KTX 2.0 spec)."""
    assert data[:12] == bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
    (vk, type_size, w, h, d, layers, faces, nlev, scheme) = struct.unpack_from("<9I", data, 12)
    dfd_off, dfd_len, kvd_off, kvd_len = struct.unpack_from("<4I", data, 48)
    levels = []
    for k in range(nlev):
        off, length, ulen = struct.unpack_from("<3Q", data, 80 + 24 * k)
        levels.append(data[off:off + length])
        assert ulen == length
    kv = {}
    p, end = kvd_off, kvd_off + kvd_len
    while p < end:
        (n,) = struct.unpack_from("<I", data, p)
        key, _, val = data[p + 4:p + 4 + n].partition(b"\0")
        kv[key.decode()] = val.rstrip(b"\0")
        p += 4 + ((n + 3) & ~3)
    dfd = data[dfd_off:dfd_off + dfd_len]
    return dict(vk=vk, type_size=type_size, w=w, h=h, d=d, layers=layers, faces=faces,
                scheme=scheme, levels=levels, kv=kv, dfd=dfd)


def test_ktx2_export_holds_every_level_bit_for_bit(baked, tmp_path):
    if not (ktx2_tool_dir() / "node_modules" / "ktx-parse").is_dir() or not shutil.which("node"):
        pytest.fail("ktx-parse or node is missing (make setup runs npm ci)")
    _, res = baked
    p = export_ktx2(res.textures["irradiance"], tmp_path / "irradiance.ktx2")
    k = _parse_ktx2(p.read_bytes())
    assert k["vk"] == 97 and k["type_size"] == 2  # VK_FORMAT_R16G16B16A16_SFLOAT
    assert (k["w"], k["h"], k["d"], k["layers"], k["faces"], k["scheme"]) == (32, 32, 0, 0, 1, 0)
    assert len(k["levels"]) == 6
    for lvl in range(6):
        want = _halves(res.textures["irradiance"], lvl, 4)
        got = np.frombuffer(k["levels"][lvl], "<f2").reshape(want.shape)
        assert np.array_equal(got.view(np.uint16), want.view(np.uint16)), lvl
    assert k["kv"]["KTXorientation"] == b"rd"
    assert json.loads(k["kv"]["bakefarm:description"]) == res.descriptions["irradiance"]
    # DFD: RGBSDA model, linear transfer, 4 signed-float 16-bit samples
    (total, vendor_type, ver_size, model, prim, transfer, flags) = struct.unpack_from("<IIIBBBB", k["dfd"], 0)
    assert (model, prim, transfer) == (1, 1, 1)
    assert (len(k["dfd"]) - 28) // 16 == 4
    ao = _parse_ktx2(export_ktx2(res.textures["ao"], tmp_path / "ao.ktx2").read_bytes())
    assert ao["vk"] == 76 and len(ao["levels"]) == 6  # VK_FORMAT_R16_SFLOAT
    with pytest.raises(TextureError, match="height map is not exported"):
        export_ktx2(res.textures["height"], tmp_path / "h.ktx2")
