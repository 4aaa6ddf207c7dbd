"""The bytes of a small bake, pinned: a refactor that changes what the baker writes fails here.

The digests were taken at dbaa772, before the protocol / domain-layer / worker-layout step of
issue 10, with the Debian 12 OpenImageIO 2.4 / OpenEXR 3.1 and the worker built by `make build`.
A deliberate change to the estimator, the texture format or the file writer updates them in
the same commit and says why.

Re-pinned for issue 13 (h13a): irradiance and ao are now sampled in 8 independently scrambled
batches of antithetic pairs (error_batches, validity = "paired"), which changes every texel's
samples; height is unchanged.

Re-pinned for issue 13 (h1, all times of day in one pass): every random number of a path has a
fixed slot whatever the lighting (a vertex takes six pairs: sun, local light and roulette,
emitter pick, emitter point, sky, bounce; integrators.h), so that the times of day of a tile can
share one path and each keep its lone bytes; irradiance changes, ao and height do not.
"""

from __future__ import annotations

import hashlib

from testkit import box, ground, merge, write_zone

from bakefarm.cli import main

PINNED_SHA256 = {
    "irradiance.exr": "17e9254737ed1cdff7b0fd29a33e7e3cbf034b3592b32d3fc5ad76cd9d2b6b80",
    "ao.exr": "bf217fa54a71ae7198df729f7f4dfc359c8e3c11d9e83b8d060634fddfc3ddbd",
    "height.exr": "0203c693bdf216c891565cc5ae7e79f15d9ebe489859eaa30ec8bb6bb42eebbe",
}


def test_a_small_bake_has_the_pinned_bytes(tmp_path, worker):
    city = merge(ground(200), box((-12, -1, -12), (-3, 14, 12)), box((3, -1, -10), (11, 7, 2)),
                 box((3, -1, 2), (11, 11, 10)), box((-3, 5, -2), (3, 6, 2)))
    sign = box((2.5, 2, 4), (3, 3, 6))
    zone = write_zone(tmp_path / "street", {"city": city, "sign": (*sign, (0.1, 0.1, 0.1))})
    out = tmp_path / "out"
    assert main(["bake", str(zone), "--tod", "noon", "--out", str(out), "--worker", str(worker),
                 "--no-progress"]) == 0
    got = {name: hashlib.sha256((out / name).read_bytes()).hexdigest() for name in PINNED_SHA256}
    assert got == PINNED_SHA256
