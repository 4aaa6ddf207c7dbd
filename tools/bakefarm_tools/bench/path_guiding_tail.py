"""The tail of the night error (docs/results.md, "Path guiding at night"): which texels hold the
p95 of the per-texel error on the light-sampling sub-zone of harbour at night, with
``lights_by_contribution``. Two seeds of the same bake give the measured error of one bake per
texel (|a - b| / sqrt 2 over the mean) beside its stated error; then the top 5 % by stated error:
their levels, valid fraction and brightness; and one guided bake's stated tail beside it.

    python -m bakefarm_tools.bench.path_guiding_tail [--spp 2048]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from bakefarm.bake import find_worker
from bakefarm.zones import load_lighting, load_zone

from ..examples import create_examples
from .accuracy import LUMA, bake_subzone, subzone

LIGHTS = {"lights_by_contribution": True}


def stated(bake) -> np.ndarray:
    return np.concatenate(
        [((lv["se"] @ LUMA) / np.maximum(lv["value"] @ LUMA, 1e-6))[lv["valid"] >= 0.5] for lv in bake.levels]
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.path_guiding_tail", description=__doc__)
    p.add_argument("--spp", type=int, default=2048)
    args = p.parse_args(argv)
    worker = find_worker()
    print(f"load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory(prefix="bakefarm-guiding-tail-") as d:
        work = Path(d)
        create_examples(work / "assets")
        zone = load_zone(work / "assets" / "zones" / "harbour")
        lighting, zb = load_lighting(zone, "night").to_job(), subzone(zone)
        a = bake_subzone(worker, zb, lighting, args.spp, LIGHTS, work, "a", seed=11)
        b = bake_subzone(worker, zb, lighting, args.spp, LIGHTS, work, "b", seed=12)
        g = bake_subzone(worker, zb, lighting, args.spp, {**LIGHTS, "estimator": "guided"}, work, "g", seed=11)
    rows = []  # level, measured, stated, valid fraction, mean
    lum = np.concatenate([(lv["value"] @ LUMA)[lv["valid"] >= 0.5] for lv in a.levels])
    floor = 0.05 * float(lum.mean())
    for k, (la, lb) in enumerate(zip(a.levels, b.levels, strict=True)):
        m = (la["valid"] >= 0.5) & (lb["valid"] >= 0.5)
        va, vb = la["value"] @ LUMA, lb["value"] @ LUMA
        mean = np.maximum(0.5 * (va + vb), floor)
        measured, se = np.abs(va - vb) / mean / np.sqrt(2), (la["se"] @ LUMA) / mean
        rows += [(k, measured[i], se[i], la["valid"][i], mean[i]) for i in zip(*np.nonzero(m), strict=True)]
    r = np.array(rows)
    top = r[r[:, 2] >= np.percentile(r[:, 2], 95)]
    print(
        f"{len(r)} free texels at {args.spp} spp: stated p95 {100 * np.percentile(r[:, 2], 95):.1f} %, "
        f"measured p95 {100 * np.percentile(r[:, 1], 95):.1f} %"
    )
    for k in range(int(r[:, 0].max()) + 1):
        print(f"  level {k}: {int((r[:, 0] == k).sum())} texels, {int((top[:, 0] == k).sum())} in the top 5 %")
    bright = np.median(top[:, 4]) / np.median(r[:, 4])
    print(f"top 5 %: valid fraction median {np.median(top[:, 3]):.2f}, brightness {bright:.2f}x the median texel")
    for name, bake in (("path+lights", a), ("guided+lights", g)):
        s = stated(bake)
        print(
            f"{name}: CPU {bake.seconds:.1f} s, stated median {100 * np.median(s):.2f} %, "
            f"p95 {100 * np.percentile(s, 95):.2f} %, p99 {100 * np.percentile(s, 99):.2f} %"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
