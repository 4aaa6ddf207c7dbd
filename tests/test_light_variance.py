"""bakefarm_tools.bench.light_variance: the jobs of its parts and the shares it gives, on arrays
with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from bakefarm_tools.bench.light_variance import PARTS, part_job, relative_errors, shares


def test_each_part_takes_away_what_it_names_and_leaves_the_job_alone():
    job = {"lighting": {"point_lights": [{"position": [0, 1, 0]}], "spot_lights": [{"position": [1, 2, 3]}]},
           "settings": {"max_bounces": 64, "lights_by_contribution": True}}
    lit = part_job(job, "emitters and sky, 1 bounce", {"light_connections": True})
    assert lit["lighting"]["point_lights"] == [] and lit["lighting"]["spot_lights"] == []
    assert lit["settings"] == {"max_bounces": 1, "lights_by_contribution": True, "light_connections": True}
    dark = part_job(job, "no emitters")
    assert dark["settings"]["skip_emissive"] is True and len(dark["lighting"]["point_lights"]) == 1
    assert job["settings"] == {"max_bounces": 64, "lights_by_contribution": True}  # untouched
    assert set(PARTS) >= {"all", "no emitters", "emitters and sky"}


def test_shares_sum_over_the_points_free_in_every_part():
    grey = np.ones((3, 3))
    results = {
        "all": {"mean": 2 * grey, "stderr": 0.2 * grey, "valid": [1, 1, 0.5]},
        "no emitters": {"mean": grey, "stderr": 0.1 * grey, "valid": [1, 1, 1]},
    }
    s = shares(results)
    assert s["all"]["points"] == 2  # the half-solid point is left out of every part
    assert s["all"]["light"] == pytest.approx(4.0, rel=1e-4)
    assert s["all"]["variance"] == pytest.approx(2 * 0.04, rel=1e-4)
    assert s["no emitters"]["light_share"] == pytest.approx(0.5)
    assert s["no emitters"]["variance_share"] == pytest.approx(0.25)


def test_relative_errors_compare_settings_point_by_point():
    grey = np.ones((4, 3))
    results = {
        "defaults": {"mean": np.array([1, 2, 4, 8])[:, None] * grey, "stderr": 0.1 * grey, "valid": [1, 1, 1, 1]},
        "other": {"mean": np.array([1, 2, 4, 8])[:, None] * grey, "stderr": 0.05 * grey, "valid": [1, 1, 1, 0]},
    }
    r = relative_errors(results, "defaults")
    assert r["defaults"]["points"] == 3  # the point not free in "other" is left out of both
    assert r["defaults"]["median"] == pytest.approx(0.1 / 2, rel=1e-4)  # relative: se over the light
    assert r["other"]["variance_ratio_median"] == pytest.approx(0.25, rel=1e-4)
    assert r["other"]["summed_ratio"] == pytest.approx(0.25, rel=1e-4)
    assert r["defaults"]["p95"] <= 0.1 + 1e-9
