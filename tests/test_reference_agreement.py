"""The baker against an independent renderer (Mitsuba 3, llvm_ad_rgb) at hundreds of points:
the Cornell box (its light is an emissive quad), an example city zone at noon and at night
(point and spot lights, emissive signs) and the Delft district at dawn. Both estimate
A(p) = pi * mean radiance over uniform sphere directions, direct sun and local lights excluded.

Pass bounds, per scene, over the points valid in both (z = (baker - mitsuba) / combined SE of
the luminance): the relative bias over all points within 3 of its standard errors and under
2 %; rms z below 1.35 (1 for perfect agreement; Mitsuba's one-emitter-per-vertex next event
and the baker's chance hits of emissive quads give heavy-tailed samples, whose standard errors
are themselves noisy); at most 3 % of points beyond |z| = 3.
"""

from __future__ import annotations

import pytest

from bakefarm_tools.examples import create_examples
from bakefarm_tools.reference.agreement import CORNELL, cornell_case, run_case, zone_case
from bakefarm_tools.reference.mitsuba_ref import mitsuba_available


@pytest.fixture(scope="module", autouse=True)
def _mitsuba_installed():
    if not mitsuba_available():
        pytest.fail("Mitsuba 3 (llvm_ad_rgb) is not usable: make setup installs it (pip mitsuba, libllvm19)")


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    dest = tmp_path_factory.mktemp("assets")
    create_examples(dest)
    return dest / "zones"


CASES = [
    # name, spp baker, spp mitsuba
    ("cornell", 4096, 2048),
    ("oldtown-noon", 1024, 1024),
    # At night Mitsuba's estimate is heavy-tailed (spot lights bounced off small bright patches, and
    # its next event picks one emitter of the zone's signs without regard to distance): at 1024
    # samples the summed bias had a standard error of 3.5-3.8 %, above the 2 % it checks. Since the
    # baker picks emitters by distance (emitters_by_contribution) its own error is small enough that
    # Mitsuba's low readings at 16,384 samples decide the test: 3.7 % of points beyond |z| 3, each
    # one where Mitsuba reads low and the baker at 262,144 samples and Mitsuba at 1,048,576 agree
    # with the baker (docs/results.md, "Signs and lamps at night"); at 65,536, 0.4 %.
    ("harbour-night", 4096, 65536),
    ("delft-dawn", 1024, 1024),
]


@pytest.mark.parametrize("name,spp_baker,spp_mitsuba", CASES)
def test_baker_agrees_with_mitsuba(name, spp_baker, spp_mitsuba, assets, worker, tmp_path):
    if name == "cornell":
        assert CORNELL.exists(), CORNELL
        job, points = cornell_case(n=300)
    else:
        zone, tod = name.split("-")
        job, points = zone_case(assets / zone, tod, n=400)
    r = run_case(worker, job, points, tmp_path, spp_baker, spp_mitsuba)
    s = r["stats"]
    print(f"\n{name}: {s['points']} points, relative bias {100 * s['rel_bias']:+.2f} % "
          f"+- {100 * s['rel_bias_se']:.2f} % (z {s['bias_z']:+.2f}), mean z {s['mean_z']:+.3f}, "
          f"rms z {s['rms_z']:.3f}, |z| > 3: {100 * s['frac_abs_z_gt3']:.1f} %, max |z| {s['max_abs_z']:.2f}")
    assert s["points"] >= 200, "hundreds of points in free space"
    assert abs(s["bias_z"]) < 3.0
    assert abs(s["rel_bias"]) < 0.02
    assert s["rms_z"] < 1.35
    assert s["frac_abs_z_gt3"] <= 0.03
