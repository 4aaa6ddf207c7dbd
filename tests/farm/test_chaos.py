"""The chaos test: a real farm (``bakefarm serve`` + watcher on a bare git remote + real C++
workers + a blob store on a tmpfs) bakes 2 zones x 2 times of day while a seeded script kills
workers (SIGKILL), kills and restarts the scheduler, stops a worker past its lease, fills the
store during uploads and during an assembly, and humans push to the remote, racing the check-in.
The driver is tests/farm/chaoskit.py (also behind ``python -m bakefarm_tools.bench chaos``).

It proves, on SQLite and on PostgreSQL:

* exactly-once results: every job of every bake has exactly one recorded result, and ran at
  most ``max_attempts`` + (faults injected) times (attempts counted in the database);
* byte-identical output: the textures and previews checked into the branch equal those of
  ``bakefarm bake`` of the same zone and time of day (git blob ids);
* no lost commit: every commit a human's ``git push`` reported as pushed is an ancestor of the
  final branch;
* nothing hangs: every bake ends (done, or failed with a message) and the check-in lands within
  a deadline that only bounds a hang.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from chaoskit import ChaosFarm, ChaosPlan, git_blob_id, make_template, reference_bake, worker_exe

PLAN = ChaosPlan(zones=("harbour", "oldtown"), tods=("dawn", "noon"), resolution=64, levels="[1, 4, 16]", tile=32,
                 samples=4, workers=2, seed=9, worker_kills=1, scheduler_restarts=1, worker_stops=1, store_fulls=2,
                 pushes_while_baking=3, push_burst=12, lease_seconds=4.0, heartbeat_s=0.5, max_attempts=3,
                 deadline_s=600.0)


@pytest.fixture(scope="module")
def chaos_inputs(tmp_path_factory):
    """The asset repository (a bare template) and ``bakefarm bake`` of every product in it."""
    if not worker_exe().exists():
        pytest.fail(f"the C++ worker is not built: {worker_exe()} (make build)")
    base = tmp_path_factory.mktemp("chaos")
    template = make_template(base, PLAN)
    zones = base / "template-work" / "zones"
    want: dict[str, Path] = {}
    for zone in PLAN.zones:
        # one product a call: a section preview shows what else was baked with it
        for tod, product in [(t, "irradiance") for t in PLAN.tods] + [(PLAN.tods[0], "ao"), (PLAN.tods[0], "height")]:
            out = reference_bake(zones / zone, tod, base / "reference" / zone / tod / product, PLAN.samples, product)
            folder = f"baked/{zone}/{tod}" if product == "irradiance" else f"baked/{zone}"
            want[f"{folder}/{product}.exr"] = out / f"{product}.exr"
            for kind in ("contact", "section"):
                preview = out / "previews" / f"{product}_{kind}.png"
                if preview.is_file():
                    want[f"{folder}/{product}_{kind}.png"] = preview
    return template, want


def test_chaos_bake_loses_nothing_duplicates_nothing_hangs_never(db_url, tmp_path, chaos_inputs):
    template, want = chaos_inputs
    report = ChaosFarm(tmp_path / "chaos", db_url, template, PLAN).run()
    print(report.summary())
    print("\n".join(report.events + report.notes))
    # the script did what it says (a skipped fault would make this test prove less)
    assert (report.kills, report.restarts, report.stops) == (1, 1, 1), report.events
    assert report.store_full == 2 or any("mount refused" in n for n in report.notes), report.events
    assert report.human_pushes >= PLAN.pushes_while_baking + 2, report.events
    # nothing hangs, nothing fails
    assert report.hung == [], report.hung
    assert report.failed == [], report.failed
    # exactly once
    assert report.duplicated == [] and report.lost == [], (report.duplicated, report.lost)
    assert report.over_bound == [], report.over_bound
    assert report.jobs > 0 and report.attempts >= report.jobs
    # no human commit lost
    assert report.lost_commits == [], f"human commits missing from the branch: {report.lost_commits}"
    # every product checked in once, byte-identical to bakefarm bake
    assert sorted(report.checked_in) == sorted(PLAN.products()), report.checked_in
    assert len(want) >= 2 * len(PLAN.products())
    differ = [p for p, f in sorted(want.items()) if report.baked_tree.get(p) != git_blob_id(f.read_bytes())]
    assert differ == [], f"not byte-identical to bakefarm bake: {differ}"
