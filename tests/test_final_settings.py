"""The final quality's adaptive settings per level (bakefarm.estimators) and a zone's own
``[quality.final]`` target_rel_error / min_samples (bakefarm.zones.quality): what the jobs carry,
what the manifest records, and clear errors naming zone.toml and the field for bad values."""

from __future__ import annotations

import pytest
from testkit import box, ground, merge, write_zone

from bakefarm.estimators import (
    FINAL_CHECK_STEPS,
    FINAL_LEVEL_FACTOR,
    FINAL_MIN_SAMPLES,
    FINAL_TARGET,
    level_target,
    product_settings,
    quality_settings,
)
from bakefarm.plan import plan_jobs
from bakefarm.zones import AssetError, load_lighting, load_zone


def _zone(tmp_path, final: str = "", preview: str = ""):
    root = write_zone(tmp_path / "z", {"city": merge(ground(40), box((-3, -1, -3), (3, 6, 3)))},
                      levels=(1.0, 4.0, 9.0))
    text = (root / "zone.toml").read_text()
    text = text.replace("[quality.final]\n", f"[quality.final]\n{final}\n").replace(
        "[quality.preview]\n", f"[quality.preview]\n{preview}\n")
    (root / "zone.toml").write_text(text)
    return root


def _targets(zone, quality="final"):
    jobs = plan_jobs(zone, load_lighting(zone, "noon"), ("irradiance", "ao"), quality)
    by_level = {}
    for j in jobs:
        if j["product"] == "irradiance":
            by_level.setdefault(j["level"], set()).add((j["settings"].get("target_rel_error"),
                                                        j["settings"].get("min_samples")))
        else:  # ao: its own adaptive settings at final (estimators.product_settings), never the zone's
            own = product_settings("ao", quality, j["level"])
            assert j["settings"].get("target_rel_error") == own.get("target_rel_error"), j["job_id"]
    return {k: v.pop() for k, v in by_level.items() if len(v) == 1}


def test_default_targets_follow_the_level_rule(tmp_path):
    zone = load_zone(_zone(tmp_path))
    want = {k: (level_target(FINAL_TARGET, FINAL_LEVEL_FACTOR, k), FINAL_MIN_SAMPLES) for k in range(3)}
    assert _targets(zone) == want
    assert want[0][0] == FINAL_TARGET
    if FINAL_LEVEL_FACTOR < 1:  # finer up the chain
        assert want[2][0] < want[1][0] < want[0][0]
    assert _targets(zone, "preview") == {0: (None, None), 1: (None, None), 2: (None, None)}


def test_level_target_is_short_and_exact():
    assert level_target(0.0125, 2**-0.5, 0) == 0.0125
    assert level_target(0.0125, 2**-0.5, 2) == 0.00625
    assert len(repr(level_target(0.0125, 2**-0.5, 1))) <= 10


def test_a_zone_sets_level_0_and_the_rule_does_the_rest(tmp_path):
    zone = load_zone(_zone(tmp_path, "target_rel_error = 0.02\nmin_samples = 16"))
    assert _targets(zone) == {k: (level_target(0.02, FINAL_LEVEL_FACTOR, k), 16) for k in range(3)}


def test_a_zone_sets_one_target_a_level(tmp_path):
    zone = load_zone(_zone(tmp_path, "target_rel_error = [0.03, 0.02, 0.01]"))
    assert _targets(zone) == {0: (0.03, FINAL_MIN_SAMPLES), 1: (0.02, FINAL_MIN_SAMPLES), 2: (0.01, FINAL_MIN_SAMPLES)}
    lighting = load_lighting(zone, "noon").to_job()
    manifest = quality_settings("final", lighting, None, zone)
    assert manifest == {"target_rel_error": 0.03, "min_samples": FINAL_MIN_SAMPLES, "check_steps": FINAL_CHECK_STEPS,
                        "level_targets": [0.03, 0.02, 0.01]}


@pytest.mark.parametrize(("final", "preview", "field", "why"), [
    ("target_rel_error = 0", "", "quality.final.target_rel_error", "0"),
    ("target_rel_error = 1.5", "", "quality.final.target_rel_error", "1.5"),
    ('target_rel_error = "tight"', "", "quality.final.target_rel_error", "expected a number"),
    ("target_rel_error = []", "", "quality.final.target_rel_error", "is empty"),
    ("target_rel_error = [0.01, 0.02]", "", "quality.final.target_rel_error", "2 targets for 3 levels"),
    ("target_rel_error = [0.01, -0.5, 0.02]", "", "quality.final.target_rel_error[1]", "-0.5"),
    ("target_rel_error = [0.01, true, 0.02]", "", "quality.final.target_rel_error[1]", ""),
    ("min_samples = 0", "", "quality.final.min_samples", "less than 1"),
    ("min_samples = 1000", "", "quality.final.min_samples", "more than samples = 32"),
    ("min_sample = 64", "", "quality.final.min_sample", "unknown field"),
    ("", "target_rel_error = 0.05", "quality.preview.target_rel_error", "[quality.final]"),
])
def test_bad_values_name_the_file_and_the_field(tmp_path, final, preview, field, why):
    root = _zone(tmp_path, final, preview)
    with pytest.raises(AssetError) as ei:
        load_zone(root)
    assert ei.value.field == field, str(ei.value)
    assert "zone.toml" in str(ei.value) and why in str(ei.value), str(ei.value)
