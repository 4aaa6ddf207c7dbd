"""The full-zone benchmark's statistics (bakefarm_tools.bench.fullzone) on synthetic data with
known answers: the reference's noise taken out of the median, p95 and RMS, weighted quantiles,
the samples-at-error line, per-texel sums, the texel draw and footprints, the exact lighting."""

import math

import numpy as np
import pytest

from bakefarm_tools.bench import fullzone as fz


def test_reference_noise_is_taken_out_of_median_p95_and_rms():
    rng = np.random.default_rng(3)
    n = 200_000
    truth = rng.uniform(1.0, 10.0, n)
    sb, sr = 0.02, 0.015  # the baker's and the reference's relative standard deviations
    baker = truth * (1 + sb * rng.standard_normal(n))
    ref = truth * (1 + sr * rng.standard_normal(n))
    e = fz.texel_errors(baker, ref, (sr * truth) ** 2)
    # |N(0, sb)|: median 0.6745 sb, p95 1.9600 sb, rms sb
    assert e["median"] == pytest.approx(0.6745 * sb, rel=0.02)
    assert e["p95"] == pytest.approx(1.9600 * sb, rel=0.02)
    assert e["rms"] == pytest.approx(sb, rel=0.02)
    # without the correction the reference's noise adds in quadrature
    both = math.hypot(sb, sr)
    assert e["raw_median"] == pytest.approx(0.6745 * both, rel=0.02)
    assert e["raw_p95"] == pytest.approx(1.9600 * both, rel=0.02)
    assert e["ref_se_median"] == pytest.approx(sr, rel=0.02)


def test_a_noiseless_reference_changes_nothing_and_the_floor_bounds_dark_texels():
    ref = np.array([1.0, 1.0, 1.0, 1e-6])
    baker = np.array([1.01, 0.98, 1.03, 0.02])
    e = fz.texel_errors(baker, ref, np.zeros(4))
    assert e["factor"] == 1.0
    # the dark texel's denominator is 0.05 x the mean reference, not 1e-6
    floor = 0.05 * ref.mean()
    errs = np.array([0.01, 0.02, 0.03, (0.02 - 1e-6) / floor])
    assert e["rms"] == pytest.approx(math.sqrt((errs**2).mean()))
    assert e["median"] == pytest.approx(np.quantile(errs, 0.5, method="hazen"))


def test_weighted_quantile():
    x = np.array([3.0, 1.0, 2.0, 5.0])
    for q in (0.1, 0.5, 0.9):  # equal weights: numpy's "hazen" quantile
        assert fz.weighted_quantile(x, q) == pytest.approx(np.quantile(x, q, method="hazen"))
        assert fz.weighted_quantile(x, q, [2, 2, 2, 2]) == pytest.approx(fz.weighted_quantile(x, q))
    # one heavy texel holds the middle; weights scale freely
    assert fz.weighted_quantile([1.0, 2.0, 3.0], 0.5, [1, 100, 1]) == 2.0
    assert fz.weighted_quantile([1.0, 2.0, 3.0], 0.95, [1, 1, 100]) == 3.0
    assert fz.weighted_quantile(x, 0.3, [1, 3, 1, 5]) == pytest.approx(fz.weighted_quantile(x, 0.3, [10, 30, 10, 50]))


def test_samples_at_error_on_a_one_over_root_n_line():
    ns = [64, 256, 1024, 4096]
    errs = [0.5 / math.sqrt(n) for n in ns]
    at = fz.samples_at_error(ns, errs, 0.5 / math.sqrt(10_000))
    assert at["n"] == pytest.approx(10_000, rel=1e-9)
    assert at["slope"] == pytest.approx(-0.5)
    assert at["extrapolated"] is True
    assert fz.samples_at_error(ns, errs, 0.5 / math.sqrt(500))["extrapolated"] is False
    assert fz.samples_at_error(ns, [0.1, 0.1, 0.2, 0.3], 0.05)["n"] is None


def test_texel_sums_mean_and_variance_of_the_mean():
    rng = np.random.default_rng(1)
    idx = rng.integers(0, 3, 5000)
    vals = rng.uniform(0, 2, (5000, 3))
    valid = rng.random(5000) > 0.2
    s = fz.TexelSums(3)
    s.add(idx[:2000], vals[:2000], valid[:2000])
    s.add(idx[2000:], vals[2000:], valid[2000:])
    for t in range(3):
        lt = fz.lum(vals[(idx == t) & valid])
        assert s.mean_lum()[t] == pytest.approx(lt.mean())
        assert s.se2()[t] == pytest.approx(lt.var(ddof=1) / len(lt))
        assert s.taken[t] == (idx == t).sum()
    m = s.merged(s)
    assert m.n[0] == 2 * s.n[0] and m.mean_lum()[0] == pytest.approx(s.mean_lum()[0])


def test_texels_are_drawn_deterministically_per_level_from_free_space():
    levels = []
    for k, size in enumerate((16, 8, 4, 2)):
        valid = np.ones((size, size))
        valid[: size // 2] = 0.5 if k else 0.0  # half of each level partly or wholly solid
        levels.append({"valid": valid, "lum": np.zeros((size, size))})
    a, b = fz.pick_texels(levels, 20), fz.pick_texels(levels, 20)
    assert all(np.array_equal(a[f], b[f]) for f in a)
    counts = np.bincount(a["level"])
    assert counts.tolist() == [5, 5, 5, 2]  # 5 per level; level 3 has only 2 free texels
    for k, r, c in zip(a["level"], a["row"], a["col"], strict=True):
        assert levels[k]["valid"][r, c] >= fz.FREE
    assert a["weight"][a["level"] == 0][0] == pytest.approx(128 / 5)
    assert a["weight"][a["level"] == 3][0] == pytest.approx(1.0)


def test_footprints_row_is_z_and_column_is_x():
    zone = {"bounds": {"x0": -10.0, "z0": 0.0, "x1": 10.0, "z1": 40.0}, "resolution": 4, "levels": [1.0, 5.0]}
    t = {"level": np.array([0, 1]), "row": np.array([1, 1]), "col": np.array([2, 0])}
    corner, side, height = fz.footprints(zone, t)
    assert corner.tolist() == [[0.0, 10.0], [-10.0, 20.0]]
    assert side.tolist() == [[5.0, 10.0], [10.0, 20.0]]
    assert height.tolist() == [1.0, 5.0]


def test_exact_lighting_file_has_a_delta_sun_and_hard_spots(tmp_path):
    (tmp_path / "lighting").mkdir()
    (tmp_path / "lighting" / "dusk.toml").write_text(
        "[sun]\nangular_radius = 0.27\n\n[[spot_lights]]\nouter_angle = 55.0\ninner_angle = 35.0\n"
        "\n[[spot_lights]]\nouter_angle = 30.0\ninner_angle = 20.0\n"
    )
    assert fz.exact_tod(tmp_path, "dusk") == "dusk-exact"
    text = (tmp_path / "lighting" / "dusk-exact.toml").read_text()
    assert "angular_radius = 0.0" in text
    assert "inner_angle = 55.0" in text and "inner_angle = 30.0" in text
    assert "35.0" not in text and "20.0" not in text


def test_bootstrap_interval_holds_the_known_median():
    rng = np.random.default_rng(5)
    n = 600
    truth = rng.uniform(1.0, 5.0, n)
    baker = truth * (1 + 0.02 * rng.standard_normal(n))
    levels = np.repeat(np.arange(6), n // 6)
    iv = fz.bootstrap_interval(baker, truth, np.zeros(n), np.ones(n), levels, draws=200)
    lo, hi = iv["median"]
    assert lo < 0.6745 * 0.02 < hi and hi - lo < 0.3 * 0.6745 * 0.02
    assert iv["p95"][0] < 1.96 * 0.02 < iv["p95"][1]
