"""bakefarm_tools.bench.adaptive_level0: the settings it bakes and the figures it gives, on arrays
with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from bakefarm_tools.bench.adaptive_level0 import compare, with_settings


def _level(lum, se, valid=None, n=None):
    lum = np.asarray(lum, dtype=np.float64)
    return {"lum": lum, "se": np.asarray(se, dtype=np.float64) * np.ones_like(lum),
            "valid": np.ones_like(lum) if valid is None else np.asarray(valid, dtype=np.float64),
            "n": np.full_like(lum, 512) if n is None else np.asarray(n, dtype=np.float64)}


def test_settings_are_replaced_removed_and_the_jobs_left_alone():
    jobs = [{"job_id": "a", "samples": 2048, "seed": 1, "settings": {"target_rel_error": 0.01, "min_samples": 64}}]
    out = with_settings(jobs, {"samples": 512, "target_rel_error": None, "check_steps": 2}, seed=9)
    assert out[0]["samples"] == 512 and out[0]["seed"] == 9
    assert out[0]["settings"] == {"min_samples": 64, "check_steps": 2}
    assert jobs[0]["settings"] == {"target_rel_error": 0.01, "min_samples": 64} and jobs[0]["samples"] == 2048


def test_a_bake_that_reads_low_where_it_states_no_error():
    ref = _level([1.0] * 4, 0.0)
    low = _level([0.98, 0.98, 1.0, 1.0], 0.0)
    c = compare(low, ref)
    assert c["bias"] == pytest.approx(-0.01)
    assert c["median"] == pytest.approx(0.01)
    assert c["rms"] == pytest.approx(np.sqrt(2 * 0.02**2 / 4))
    assert c["stated_over_actual"] == 0.0  # it states none of it


def test_the_references_noise_is_taken_out_and_partly_solid_texels_left_out():
    rng = np.random.default_rng(3)
    truth = np.full(20000, 2.0)
    ref = _level(truth + rng.normal(0, 0.02, truth.size), 0.02)
    bake = _level(truth + rng.normal(0, 0.04, truth.size), 0.04, valid=np.r_[np.ones(19999), 0.5])
    c = compare(bake, ref)
    assert c["texels"] == 19999
    assert c["rms"] == pytest.approx(0.02, rel=0.03)  # 0.04 / 2, the reference's 0.01 taken out
    assert c["stated_over_actual"] == pytest.approx(1.0, abs=0.03)
    assert c["median"] == pytest.approx(0.6745 * 0.02, rel=0.05)
    assert abs(c["bias"]) < 3 * 0.04 / 2 / np.sqrt(truth.size) * 1.5


def test_no_free_texel_is_an_error():
    with pytest.raises(ValueError, match="no texel is free"):
        compare(_level([1.0], 0.0, valid=[0.5]), _level([1.0], 0.0))


def test_each_variant_has_a_folder_of_its_own():
    from bakefarm_tools.bench.adaptive_level0 import folder_for

    a, b = {"min_samples": 256, "check_steps": 2}, {"check_steps": 2, "min_samples": 256}
    assert folder_for(a) == folder_for(b) != folder_for({"min_samples": 512, "check_steps": 2})
