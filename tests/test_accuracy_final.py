"""The final quality's chart (bakefarm_tools.bench.accuracy_final) measures what its report says:
per-texel relative error with the floor at 5 % of the level mean, over texels valid in both, the
per-level target rule of each candidate, and the cheapest candidate meeting the aim everywhere."""

from __future__ import annotations

import numpy as np
import pytest

from bakefarm.estimators import FINAL_LEVEL_FACTOR, FINAL_SAMPLES, quality_settings
from bakefarm_tools.bench.accuracy import Bake
from bakefarm_tools.bench.accuracy_final import Candidate, candidates, cheapest_meeting_aim, texel_errors


def _level(lum, valid):
    lum = np.asarray(lum, float)
    return {"value": np.repeat(lum[..., None], 3, -1), "valid": np.asarray(valid, float)}


def test_texel_errors_are_relative_with_a_floor_and_skip_invalid_texels():
    ref = Bake([_level([[1.0, 1.0], [2.0, 0.0]], [[1, 1], [1, 1]])], 1.0, 0)
    got = Bake([_level([[1.01, 0.9], [2.0, 0.02]], [[1, 0], [1, 1]])], 1.0, 0)
    (e,) = texel_errors(got, ref)
    floor = 0.05 * np.mean([1.0, 1.0, 2.0, 0.0])  # the level mean over texels valid in the reference
    assert e == pytest.approx([0.01, 0.0, 0.02 / floor])  # the invalid texel (0.9) is left out


def test_candidate_level_targets_follow_their_factor():
    c = Candidate("x", 1024, {"target_rel_error": 0.02, "min_samples": 64}, 0.5)
    assert [c.level_settings(k) for k in range(3)] == [{"target_rel_error": 0.02}, {"target_rel_error": 0.01},
                                                       {"target_rel_error": 0.005}]
    assert Candidate("path", 256).level_settings(2) == {}


def test_the_shipped_final_is_a_candidate():
    lighting = {"sky": {"type": "constant", "radiance": [1, 1, 1]}, "point_lights": [], "spot_lights": []}
    shipped = candidates(lighting)[-1]
    assert shipped.samples == FINAL_SAMPLES and shipped.level_factor == FINAL_LEVEL_FACTOR
    assert shipped.settings == quality_settings("final", lighting)


def test_cheapest_meeting_aim_needs_every_zone():
    def rep(rows):
        return {"tod": "noon", "rows": [{"name": n, "cpu": c, "median": m, "p95": p} for n, c, m, p in rows]}

    reports = [rep([("a", 1.0, 0.009, 0.04), ("b", 2.0, 0.008, 0.03)]),
               rep([("a", 1.0, 0.012, 0.04), ("b", 2.0, 0.009, 0.049)])]
    assert cheapest_meeting_aim(reports) == [("a", 2.0, False, False), ("b", 4.0, True, True)]
    reports[1]["tod"] = "night"  # the by-day flag leaves the night out
    assert cheapest_meeting_aim(reports)[0] == ("a", 2.0, False, True)
