"""The baker against Mitsuba on an open-shell courtyard (issue 13, item 3): rooms without roofs, a
box missing its floor, a lone facade plane and a closed box on a ground plane, sun and sky
(bakefarm_tools.reference.open_shell; full figures: python -m bakefarm_tools.bench.open_shell,
docs/results.md "Open-shell agreement with Mitsuba (issue 13)").

Every bound is in standard errors of the mean relative difference, from both renderers' per-point
standard errors (the baker's from its error batches, Mitsuba's from its sample variance), except
the physical one, which is a measured bias of the baker's conventions and is bounded by the figure
measured plus a margin (it is not noise).
"""

from __future__ import annotations

import numpy as np
import pytest

from bakefarm_tools.bench.open_shell import measure, region_mask
from bakefarm_tools.reference import open_shell as scene
from bakefarm_tools.reference.mitsuba_ref import mitsuba_available

SAMPLES = 1024  # a point, both renderers
OUTSIDE = 700  # points outside the shells' footprints (all points over a footprint are kept)
PAIRED, W_ONLY = ("paired", 1.0, True), ("w_only", 1.0, True)  # (validity, texel rule, sample_emitters)
PAIRED_CHANCE_HITS = ("paired", 1.0, False)


@pytest.fixture(scope="module", autouse=True)
def _mitsuba_installed():
    if not mitsuba_available():
        pytest.fail("Mitsuba 3 (llvm_ad_rgb) is not usable: make setup installs it (pip mitsuba, libllvm19)")


@pytest.fixture(scope="module")
def result(worker, tmp_path_factory):
    pts = scene.grid_points()
    outside = np.flatnonzero(region_mask(pts, "outside"))
    keep = np.sort(
        np.concatenate(
            [
                np.flatnonzero(~region_mask(pts, "outside")),
                np.random.default_rng(3).choice(outside, OUTSIDE, replace=False),
            ]
        )
    )
    pts = pts[keep]
    rules = (PAIRED, W_ONLY)
    refs = ("physical", "matched", "matched_w_only")
    r = measure(worker, tmp_path_factory.mktemp("open-shell"), SAMPLES, SAMPLES, pts, rules, refs, log=lambda s: None)
    r["points"] = pts
    return r


@pytest.fixture(scope="module")
def night(worker, tmp_path_factory):
    """The night case (an emissive panel over the tube) at the points over the shells."""
    pts = scene.grid_points()
    pts = pts[~region_mask(pts, "outside")]
    rules = (PAIRED, W_ONLY, PAIRED_CHANCE_HITS)
    work = tmp_path_factory.mktemp("open-shell-night")
    refs = ("matched", "matched_w_only")
    return measure(worker, work, SAMPLES, SAMPLES, pts, rules, refs, "night", log=lambda s: None)


def _show(name, x):
    print(
        f"\n{name}: {x['points']} points, mean relative difference {100 * x['bias']:+.2f} % "
        f"+- {100 * x['bias_se']:.2f} %, ratio of sums {100 * x['ratio_bias']:+.2f} %, rms z {x['rms_z']:.2f}"
    )


def test_the_paired_rule_keeps_the_reachable_points_and_drops_the_closed_insides(result):
    """Unreachable points (inside the floorless box on the ground, inside the closed box) are all
    declared invalid; the only reachable points declared invalid are inside the roofless room with a
    floor (every direction meets a back face, up through the opening pairs with the floor's back)."""
    pts, reach = result["points"], result["reachable"]
    valid = result["bakes"][PAIRED]["valid"] > 0
    assert not (valid & ~reach).any()
    dropped = reach & ~valid
    assert dropped.sum() > 0
    assert (scene.shell_of(pts[dropped]) == "roofless").all()
    assert (pts[dropped][:, 1] < scene.SHELLS["roofless"][4]).all()
    # w_only keeps the floorless box's inside (its downward samples meet the ground's front face).
    w_valid = result["bakes"][W_ONLY]["valid"] > 0
    assert (w_valid & ~reach).any()


@pytest.mark.parametrize("rule,reference", [(PAIRED, "matched"), (W_ONLY, "matched_w_only")])
def test_baker_agrees_with_mitsuba_under_the_same_conventions(result, rule, reference):
    """Two-sided surfaces (the baker shades a back face reached from free space with its normal
    flipped) and the same sample rule: no bias within 3 standard errors, and per point within noise
    (rms z)."""
    for region in ("all", "outside", "tube"):
        x = result["table"][rule][(reference, region)]
        _show(f"{rule} vs {reference}, {region}", x)
        assert x["points"] >= 100
        assert abs(x["bias"]) < 3 * x["bias_se"] + 1e-4
        assert x["rms_z"] < 1.25


def test_default_rule_against_the_physical_reference(result):
    """Mitsuba with two-sided surfaces and every direction counted: the physical A(p) at reachable
    points. With back faces shading like front faces the default rule reads -0.75 % (+- 0.01) there
    on the full grid, within the issue's 1 %: what is left is the directions the rule drops (behind
    the facade its sunlit back is left out; docs/results.md). This subset keeps every point over a
    shell and a quarter of the others: -0.48 % (+- 0.06); w_only +1.1 % (+16 % in the roofless
    room, over-weighted here). Bounded by the aim, |bias| < 1 %, so that it does not grow unseen."""
    x = result["table"][PAIRED][("physical", "all")]
    _show("paired vs physical", x)
    assert x["points"] >= 800
    assert -0.01 < x["bias"] < 0.0
    w = result["table"][W_ONLY][("physical", "all")]
    _show("w_only vs physical", w)
    assert abs(w["bias"]) < 0.02


def test_night_chance_hits_agree_with_mitsuba(night):
    """Without emitter sampling the baker's estimate of the mean over the kept directions agrees
    with Mitsuba's (the ray's own hits of the lamp), in the tube too. At night a point's estimate
    has a relative error of up to 20 %, so the mean of per-point ratios is biased by its noisy
    denominators (Jensen: + var/mean^2, about +5 % here): the ratio of sums is compared instead;
    chance hits of the lamp on both sides give heavy tails (rms z up to 1.4)."""
    for region in ("all", "tube"):
        x = night["table"][PAIRED_CHANCE_HITS][("matched", region)]
        _show(f"night, paired without emitter NEE vs matched, {region}", x)
        assert x["points"] >= 100
        assert abs(x["ratio_bias"]) < 3 * x["ratio_bias_se"] + 1e-4
        assert x["rms_z"] < 1.5


@pytest.mark.parametrize("rule,reference", [(PAIRED, "matched"), (W_ONLY, "matched_w_only")])
def test_night_emitter_sampling_at_the_point_agrees_with_mitsuba(night, rule, reference):
    """The baker's emitter sampling at p (the default) counts a lamp direction only where the rule
    would keep a sample along it, and every sample adds it, kept or not, over the kept count: the
    same mean over the kept directions as the chance hits (before: -38 % in the tube, docs/results.md).
    Per point (rms z) only in the tube, under the lamp: away from it Mitsuba's chance hits miss the
    small lamp at most points at this sample count, and its sample variance then understates its
    error (rms z 2.1 over all the points over the shells, 1.0 in the tube)."""
    for region in ("all", "tube"):
        x = night["table"][rule][(reference, region)]
        _show(f"night, {rule} (emitter NEE) vs {reference}, {region}", x)
        assert x["points"] >= 100
        assert abs(x["ratio_bias"]) < 3 * x["ratio_bias_se"] + 1e-4
    assert night["table"][rule][(reference, "tube")]["rms_z"] < 1.5
