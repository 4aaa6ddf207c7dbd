"""The baker's stated per-texel error is honest (issue 13, item 1): on the example zones, at
every level, the stated standard error and the measured seed-to-seed spread agree within a
factor 0.8-1.25.

bakefarm_tools.bench.error_calibration bakes a 32 x 32 window of every level (the whole level
when smaller) of each example zone at noon, 64 samples, with pairs of independent seeds (more
pairs on the small upper levels), and estimates r = stated / measured with its standard error
from the delta method over texels. The bounds come from that standard error: the test first
requires se(r) <= 0.05, so that a ratio of 1 lies more than 4 standard errors inside both
bounds (a false failure has a probability below 1e-4 per level), and then requires the
measured r itself within [0.8, 1.25]. Full zones: `python -m bakefarm_tools.bench errors`.
"""

from __future__ import annotations

import pytest

from bakefarm_tools import examples
from bakefarm_tools.bench.error_calibration import bake_windows, zone_ratios

PAIRS = (6, 3, 2, 2, 4, 8, 16, 32, 64)  # seed pairs per level (harbour L0: 32 free texels in the window)


@pytest.fixture(scope="module")
def example_zones(tmp_path_factory):
    d = tmp_path_factory.mktemp("examples")
    examples.create_examples(d)
    return sorted(p for p in (d / "zones").iterdir() if (p / "zone.toml").is_file())


def test_stated_error_matches_the_seed_to_seed_spread_on_every_zone_and_level(example_zones, worker, tmp_path):
    assert len(example_zones) >= 3
    bad = []
    for zone_dir in example_zones:
        baked = bake_windows(worker, zone_dir, "noon", tmp_path, 64, 32, PAIRS)
        for level, (r, se, n) in sorted(zone_ratios(baked).items()):
            assert se <= 0.05, f"{zone_dir.name} L{level}: too few texels to judge (se {se:.3f}, n {n})"
            if not 0.8 <= r <= 1.25:
                bad.append(f"{zone_dir.name} L{level}: stated/measured {r:.3f} +- {se:.3f} (n {n})")
    assert not bad, "; ".join(bad)
