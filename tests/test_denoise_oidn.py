"""The Open Image Denoise slice denoiser (bakefarm_tools.denoise_oidn, pyoidn on the CPU): it runs,
gives the same bytes for the same input in one process and in two, keeps what the stated error
says is converged, and on an analytic scene (a plane under a constant sky, baked by the worker)
its bias stays within what the bake's stated standard errors allow."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bakefarm_tools.bench.denoise import bake_levels, features, plane_scene
from bakefarm_tools.denoise_oidn import LUMA, OidnSettings, denoise_level_oidn, oidn_filter

#: half floats (the slices' R, G, B) round a value by up to 2^-11 of itself: the same way at every
#: texel of a constant field, so the baked mean may sit that far from the exact value
HALF_ROUNDING = 2.0**-11


def noisy_level(seed: int = 3, n: int = 48):
    """A level with a shadow edge, noise of 10 % and an invalid block, as a bake would give it."""
    rng = np.random.default_rng(seed)
    truth = np.full((n, n, 3), 40.0)
    truth[:, n // 2 :] = 8.0
    value = np.maximum(truth * (1 + 0.1 * rng.standard_normal((n, n, 3))), 0)
    valid = np.ones((n, n))
    valid[4:10, 4:10] = 0.0
    value[4:10, 4:10] = 0.0
    se = 0.1 * truth
    ao = np.clip(0.8 + 0.05 * rng.standard_normal((n, n)), 0, 1)
    height = np.zeros((n, n))
    height[:, n // 2 - 2 : n // 2] = 12.0  # a wall beside the edge
    return value, valid, se, ao, height


SETTINGS = {
    "default": OidnSettings(),
    "rt ao aux": OidnSettings(filter_type="RT", aux="ao", clean_aux=False, target=0.0, keep_sum=False),
    "rt geometry aux clean": OidnSettings(filter_type="RT", aux="geometry", clean_aux=True, target=0.0, keep_sum=False),
    "lightmap alone": OidnSettings(filter_type="RTLightmap", target=0.0, keep_sum=False),
    "lightmap blend sum kept": OidnSettings(filter_type="RTLightmap"),
}


def _digest(settings: OidnSettings) -> str:
    value, valid, se, ao, height = noisy_level()
    out = denoise_level_oidn(value, valid, se, ao, height, 2.0, 1.0, settings)
    return hashlib.sha256(out.tobytes()).hexdigest()


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_oidn_denoises_and_keeps_invalid_texels(name):
    value, valid, se, ao, height = noisy_level()
    out = denoise_level_oidn(value, valid, se, ao, height, 2.0, 1.0, SETTINGS[name])
    assert out.shape == value.shape and np.isfinite(out).all() and (out >= 0).all()
    assert np.array_equal(out[4:10, 4:10], value[4:10, 4:10]), "invalid texels are the fill's, not changed"
    n = value.shape[0]
    flat = (slice(12, n - 4), slice(4, n // 2 - 4))  # the bright side, away from the edge and the hole
    noise_in = float(np.std(value[flat] @ LUMA) / 40.0)
    noise_out = float(np.std(out[flat] @ LUMA) / 40.0)
    assert noise_out < 0.6 * noise_in, (noise_in, noise_out)


@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_oidn_same_bytes_in_one_process(name):
    assert _digest(SETTINGS[name]) == _digest(SETTINGS[name])


def test_oidn_same_bytes_in_two_processes_and_with_other_thread_counts():
    def run(threads=None):
        code = (
            f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
            "import bakefarm_tools.denoise_oidn as d\n"
            + (f"d.THREADS = {threads}\n" if threads else "")
            + "from test_denoise_oidn import SETTINGS, _digest\n"
            "print(' '.join(_digest(SETTINGS[k]) for k in sorted(SETTINGS)))\n"
        )
        return subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=120)

    here = " ".join(_digest(SETTINGS[k]) for k in sorted(SETTINGS))
    assert run().stdout.strip() == run().stdout.strip() == here
    assert run(threads=1).stdout.strip() == here, "OIDN's result does not depend on its thread count"


def test_blend_keeps_texels_whose_stated_error_is_below_target():
    value, valid, se, ao, height = noisy_level()
    se = se.copy()
    se[20:30, 2:20] = 0.001 * value[20:30, 2:20]  # 0.1 % stated error: converged
    out = denoise_level_oidn(value, valid, se, ao, height, 2.0, 1.0, OidnSettings(target=0.02))
    # the error is pooled over 3x3 texels: the block's own border sees its noisy neighbours
    assert np.array_equal(out[21:29, 3:19], value[21:29, 3:19])
    assert not np.array_equal(out[20, 3:19], value[20, 3:19])
    assert not np.array_equal(out[12:20, 2:20], value[12:20, 2:20])


def test_keep_sum_keeps_the_baked_sum_of_a_level():
    value, valid, se, _, height = noisy_level()
    value[30, 5] = 4000.0  # a firefly: OIDN removes it, and its energy with it
    ok = valid >= 0.5
    for keep in (True, False):
        out = denoise_level_oidn(value, valid, se, height=height, settings=OidnSettings(target=0.0, keep_sum=keep))
        ratio = float((out[ok] @ LUMA).sum() / (value[ok] @ LUMA).sum())
        if keep:
            assert abs(ratio - 1) < 1e-9
        else:
            assert ratio < 0.995, "without it the firefly's energy is gone"


def test_levels_below_min_size_are_kept_and_tiny_ones_run():
    value, valid, se, _, _ = noisy_level(n=8)
    assert np.array_equal(denoise_level_oidn(value, valid, se, settings=OidnSettings(min_size=16)), value)
    for n in (1, 2, 4):  # the padding makes even a 1x1 level a valid OIDN input
        img = np.full((n, n, 3), 25.0, np.float32)
        assert np.allclose(oidn_filter(img, filter_type="RTLightmap"), 25.0, rtol=2e-3)


def test_oidn_bias_on_a_gradient_sky_plane_within_the_stated_error(worker, tmp_path):
    """A 40 km plane of albedo 0.6 under a gradient sky (bench.denoise.plane_scene): the same exact
    A at every texel, and real noise (4 % per texel at 64 samples). The denoised mean must lie
    within 4 standard errors of the mean (from the stated se of every texel) plus the half-float
    rounding of A, and its per-texel RMS difference from A must be below the raw bake's: it
    removes noise and adds no structure of its own."""
    zb, lighting, exact = plane_scene(tmp_path, "gradient sky", resolution=32, levels=(1.0, 4.0))
    levels = bake_levels(worker, zb, lighting, "irradiance", 64, tmp_path, "plane", seed=5)
    feats = features(worker, zb, lighting, tmp_path)
    raw = np.concatenate([(lv["value"] @ LUMA).ravel() for lv in levels]) / exact - 1
    se = np.concatenate([(lv["se"] @ LUMA).ravel() for lv in levels]) / exact
    se_mean = math.sqrt(float((se**2).sum())) / se.size
    assert abs(raw.mean()) <= 4 * se_mean + HALF_ROUNDING, "the bake itself is unbiased"
    for name, settings in SETTINGS.items():
        den = []
        for lv, f in zip(levels, feats, strict=True):
            out = denoise_level_oidn(
                lv["value"], lv["valid"], lv["se"], f["ao"], f["height"], f["level_height"], f["texel_m"], settings
            )
            den.append((out @ LUMA).ravel())
        den = np.concatenate(den) / exact - 1
        assert abs(den.mean()) <= 4 * se_mean + HALF_ROUNDING, (name, den.mean(), se_mean)
        assert np.sqrt(np.mean(den**2)) < 0.7 * np.sqrt(np.mean(raw**2)), name


def test_denoise_slices_of_a_bake_writes_a_folder_that_assembles(worker, tmp_path):
    """`python -m bakefarm_tools.denoise_slices`: a real bake's irradiance slices denoised into
    another folder (valid and statistics as baked, the settings in an attribute and the manifest),
    the same bytes twice, and `bakefarm assemble` makes textures of it; the bake is untouched."""
    from testkit import box, ground, merge, write_zone

    from bakefarm.cli import main as bakefarm_main
    from bakefarm.slices import read_slice_exr
    from bakefarm_tools.denoise_slices import main

    city = merge(ground(200), box((-12, -1, -12), (-3, 14, 12)), box((3, -1, -10), (11, 7, 2)))
    zone = write_zone(tmp_path / "street", {"city": city})
    bake = tmp_path / "bake"
    argv = ["bake", str(zone), "--tod", "noon", "--out", str(bake), "--worker", str(worker), "--no-progress"]
    assert bakefarm_main(argv) == 0
    baked = {p.name: p.read_bytes() for p in (bake / "slices").glob("*.exr")}
    assert main([str(bake), "--out", str(tmp_path / "a")]) == 0
    assert main([str(bake), "--out", str(tmp_path / "b")]) == 0
    assert baked == {p.name: p.read_bytes() for p in (bake / "slices").glob("*.exr")}
    for name in baked:
        a, b = (tmp_path / "a" / "slices" / name).read_bytes(), (tmp_path / "b" / "slices" / name).read_bytes()
        assert a == b, name
    for k in range(3):
        raw = read_slice_exr(bake / "slices" / f"irradiance_L{k}.exr")
        den = read_slice_exr(tmp_path / "a" / "slices" / f"irradiance_L{k}.exr")
        assert np.array_equal(raw.valid, den.valid) and all(
            np.array_equal(raw.stats[s], den.stats[s]) for s in raw.stats
        )
        assert '"oidn"' in den.attrs["bakefarm:denoiser"]
        if raw.size >= 16:
            assert not np.array_equal(raw.values, den.values), k
    assert "denoiser" in json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert bakefarm_main(["assemble", str(tmp_path / "a"), "--out", str(tmp_path / "a")]) == 0
    assert (tmp_path / "a" / "irradiance.exr").is_file()
    assert main([str(bake), "--out", str(bake)]) == 2
    assert main([str(tmp_path / "nothing"), "--out", str(tmp_path / "c")]) == 1
