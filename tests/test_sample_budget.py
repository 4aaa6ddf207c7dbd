"""bakefarm_tools.bench.sample_budget on slice channels with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from bakefarm_tools.bench.sample_budget import level_budget


def _channels(lum, n, valid, rel_se):
    lum = np.asarray(lum, dtype=np.float32)
    c = {ch: lum.copy() for ch in "RGB"}
    c.update({f"se.{ch}": (lum * np.asarray(rel_se, dtype=np.float32)) for ch in "RGB"})
    c["n"] = np.asarray(n, dtype=np.float32)
    c["valid"] = np.asarray(valid, dtype=np.float32)
    return c


def test_capped_texels_their_share_and_what_a_floored_target_takes():
    # four free texels of mean 1: two at the cap (one dark), two that stopped early
    c = _channels([1.6, 0.02, 1.2, 1.18], [2048, 2048, 512, 256], [1, 1, 1, 0.4], [0.02, 0.5, 0.01, 0.01])
    r = level_budget(c, cap=2048, target=0.01)
    assert r["texels"] == 4 and r["samples"] == 2048 * 2 + 512 + 256
    assert r["capped"] == 0.5
    assert r["capped_samples"] == pytest.approx(4096 / 4864)
    assert r["capped_dark"] == 0.5  # 0.02 < a tenth of the mean
    assert r["capped_inside"] == 0.0
    assert r["capped_rel_se"] == pytest.approx(0.26)  # median of 2 % and 50 %
    # the dark texel's error against a floor of 0.05 x mean: 0.01 / 0.05 = 0.2 -> (0.2 / 0.01)^2 x 2048,
    # kept within what it took; the bright capped one needs (0.02 / 0.01)^2 x 2048, also capped;
    # the two that stopped keep their samples
    assert r["floored_samples"] == pytest.approx(2048 + 2048 + 512 + 256)


def test_a_floor_saves_samples_on_dark_texels_only():
    mean_lum = [1.0] * 9 + [0.01]
    c = _channels(mean_lum, [2048] * 10, [1] * 10, [0.005] * 9 + [1.0])
    r = level_budget(c, cap=2048, target=0.01)
    # bright texels at half the target would have stopped at a quarter of their samples
    bright = 9 * 2048 / 4
    # the dark one: se 0.01 against 1 % of the floor (0.05 x mean 0.901) = 0.00045 -> capped at what it took
    assert r["floored_samples"] == pytest.approx(bright + 2048)
