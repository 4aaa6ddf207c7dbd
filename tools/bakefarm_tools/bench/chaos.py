"""Chaos benchmark: a real farm baking several zones x times of day, first fault-free, then
while a seeded script kills workers (SIGKILL) and the scheduler, stops workers past their
lease, fills and frees the store (a tmpfs), and humans push to the remote, racing the check-in.

    python -m bakefarm_tools.bench chaos          (make bench-chaos)
    BAKEFARM_BENCH_CHAOS_DB=postgresql|both  (default sqlite)
    BAKEFARM_BENCH_CHAOS_SEED=N              (default 11)

The driver is the chaos test's (tests/farm/chaoskit.py; this benchmark runs from the source
tree).  Printed: faults injected, extra attempts, wall time against the fault-free run of the
same repository in the same run (ratio), lost / duplicated / hung counts, human commits
missing from the branch, whether the baked tree (every file under baked/, git blob ids) is
byte-identical to the fault-free run's, and the load average.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

NAME = "chaos"
REPO = Path(__file__).resolve().parents[3]


def _driver():
    kit = REPO / "tests" / "farm"
    if not (kit / "chaoskit.py").is_file():
        raise RuntimeError(f"the chaos driver is not there: {kit / 'chaoskit.py'} (run from the source tree)")
    if str(kit) not in sys.path:
        sys.path.insert(0, str(kit))
    import chaoskit
    import farmkit

    return chaoskit, farmkit


def plan(seed: int):
    chaoskit, _ = _driver()
    return chaoskit.ChaosPlan(zones=("harbour", "oldtown", "downtown"), tods=("dawn", "noon", "night"),
                              resolution=64, levels="[1, 4, 16]", tile=32, samples=4, workers=2, seed=seed,
                              worker_kills=4, scheduler_restarts=3, worker_stops=2, store_fulls=2,
                              pushes_while_baking=6, push_burst=20, lease_seconds=4.0, heartbeat_s=0.5,
                              max_attempts=3, store_mb=64, deadline_s=1800.0)


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _one(work: Path, db: str, seed: int, say) -> list[str]:
    chaoskit, farmkit = _driver()
    p = plan(seed)
    base = work / db
    base.mkdir(parents=True)
    cluster = None
    try:
        if db == "postgresql":
            cluster = farmkit.PostgresCluster()
            urls = [cluster.new_database(), cluster.new_database()]
        else:
            urls = [f"sqlite:///{base / 'free.db'}", f"sqlite:///{base / 'chaos.db'}"]
        template = chaoskit.make_template(base, p)
        say(f"   {db}: fault-free run ({len(p.products())} products)")
        free = chaoskit.ChaosFarm(base / "free", urls[0], template, p.fault_free(), log=say).run()
        say(f"   {db}: chaos run (seed {seed})")
        chaos = chaoskit.ChaosFarm(base / "chaos", urls[1], template, p, log=say).run()
    finally:
        if cluster is not None:
            cluster.stop()
    differ = chaoskit.compare_trees(chaos.baked_tree, free.baked_tree)
    identical = not differ and bool(free.baked_tree)
    rows = [
        f"| {db} | {chaos.kills} | {chaos.restarts} | {chaos.stops} | {chaos.store_full} ({chaos.store_full_hit}) "
        f"| {chaos.human_pushes} ({chaos.checkin_rejections}) | {chaos.extra_attempts} ({chaos.unexplained_extra}) "
        f"| {chaos.max_job_attempts} "
        f"| {free.wall_s:.1f} | {chaos.wall_s:.1f} | {chaos.wall_s / free.wall_s:.2f} "
        f"| {len(chaos.lost)} | {len(chaos.duplicated)} | {len(chaos.hung)} | {len(chaos.lost_commits)} "
        f"| {len(chaos.failed)} | {'yes' if identical else 'NO'} ({len(chaos.baked_tree)} files) |"]
    notes = []
    for what, r in (("fault-free", free), ("chaos", chaos)):
        for prob in r.problems():
            notes.append(f"- {db} {what}: {prob}")
        for n in r.notes:
            notes.append(f"- {db} {what}: {n}")
    if differ:
        notes.append(f"- {db}: differs from the fault-free run: {differ[:20]}")
    notes.append(f"- {db} chaos script: " + "; ".join(e.split(" s  ", 1)[-1].strip() for e in chaos.events
                                                      if "pushed" not in e))
    return rows + ["NOTES"] + notes


def run(work: Path) -> str:
    which = os.environ.get("BAKEFARM_BENCH_CHAOS_DB", "sqlite")
    dbs = ("sqlite", "postgresql") if which == "both" else (which,)
    seed = int(os.environ.get("BAKEFARM_BENCH_CHAOS_SEED", "11"))
    p = plan(seed)

    def say(text):
        print(text, flush=True)

    load0 = _load()
    rows, notes = [], []
    for db in dbs:
        out = _one(Path(work), db, seed, say)
        i = out.index("NOTES")
        rows += out[:i]
        notes += out[i + 1:]
    load1 = _load()
    head = [
        "## Chaos: faults during a farm bake",
        "",
        f"{len(p.zones)} zones x {len(p.tods)} times of day ({', '.join(p.zones)}; {', '.join(p.tods)}): "
        f"{len(p.products())} products at {p.resolution} texels, levels {p.levels}, tiles of {p.tile}, "
        f"{p.samples} samples; {p.workers} C++ workers (1 thread each), lease {p.lease_seconds:g} s, "
        f"max_attempts {p.max_attempts}, seed {seed}. The fault-free run bakes the same repository first.",
        "Extra attempts: attempts beyond one per job (in brackets: those of jobs no fault touched). "
        "Store full: episodes (in brackets: those a log line said a write hit). Human pushes (in brackets: "
        "the farm's check-in pushes the remote refused because a human pushed first).",
        "",
        "| db | worker kills | scheduler restarts | stops past lease | store full | human pushes | extra attempts "
        "| max attempts of a job | fault-free s | chaos s | ratio | lost | duplicated | hung | lost human commits "
        "| failed bakes | byte-identical |",
        "|---|" + "---:|" * 15 + "---|",
    ]
    tail = ["", f"load average before {load0}, after {load1} ({os.cpu_count()} cores)", ""] + notes
    return "\n".join(head + rows + tail)
