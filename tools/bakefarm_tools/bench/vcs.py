"""Commit-triggered rebakes: commit-to-check-in latency of the demo edit, split into detection,
planning, baking, assembly, check-in (and its push), and the farm's overhead against its baking time.

The demo's setup (bakefarm_tools.demo) with two example zones: a bare remote and a clone, the
scheduler with the watcher inside (SQLite, local store), two local workers.  After the first
check-in, the demo edit -- a building moved in one zone (3 times of day + AO + height) and the
sun of one time of day turned in the other (1 product) -- is pushed and announced by a signed
webhook, ``ROUNDS`` times (each edit different, so nothing is a cache hit).  Baselines in the
same run, round by round: the same rounds on a farm as before issue 14 (``REFERENCE_ENV``: the
assembly of before, nothing pushed ahead) and on one with the assembly of now that pushes
everything with the check-in (``NO_PUSH_AHEAD_ENV``: the check-in before objects were pushed
ahead to a staging ref), and ``bakefarm bake`` of the same six products on this machine.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import time
from pathlib import Path

NAME = "vcs"
ZONES = ["harbour", "oldtown"]
SAMPLES = 4
ROUNDS = 3
PARTS = ("detection", "planning", "baking", "assembly", "check-in", "push", "ahead", "waiting", "total")


def _local_baseline(work: Path, products: list[str], samples: int) -> float:
    """Wall time of ``bakefarm bake`` of the same products (one process per product, all cores)."""
    from bakefarm.bake import bake

    t0 = time.perf_counter()
    for i, key in enumerate(products):
        parts = key.split("/")
        zone, tod, product = (parts[0], parts[1], parts[2]) if len(parts) == 3 else (parts[0], None, parts[1])
        bake(work / "zones" / zone, tod, work.parent / f"baseline-{i}", quality="preview", products=(product,),
             samples=samples, progress=False)
    return time.perf_counter() - t0


#: the assembly before issue 14 (one bake at a time, nothing streamed, slices read back, matplotlib
#: previews): the scheduler of the baseline rounds runs with these; the textures are the same bytes
REFERENCE_ENV = {"BAKEFARM_ASSEMBLY": "reference", "BAKEFARM_PREVIEWS": "matplotlib", "BAKEFARM_VCS_PUSH_AHEAD": "0"}
#: the check-in before objects were pushed ahead: every product's objects go with the check-in's push
NO_PUSH_AHEAD_ENV = {"BAKEFARM_VCS_PUSH_AHEAD": "0"}


def _timing(rec: dict, pushed: float) -> dict:
    """The demo's latency split plus the check-in's own push and the time spent ahead of it:
    fetching, writing and pushing ready products' objects while others still baked (summed over
    the products; only a last product's staging is on the critical path, inside check-in)."""
    from ..demo import latency

    out = latency(rec, pushed)
    nan = float("nan")  # a scheduler that does not record it (a base tree before these records)
    out["push"] = (rec.get("checkin_parts") or {}).get("push", nan)
    bakes = rec.get("bakes", {}).values()
    out["ahead"] = sum((b.get("staged_s") or 0.0) + (b.get("pushed_ahead_s") or 0.0) for b in bakes) \
        if any("staged_s" in b for b in bakes) else nan
    return out


def _f(x: float, digits: int = 2) -> str:
    return "-" if x != x else f"{x:.{digits}f}"


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _textures(demo) -> dict[str, str]:
    """sha256 of every checked-in texture at the remote's head."""
    import hashlib

    from ..demo import git

    names = git(demo.work, "ls-tree", "-r", "--name-only", "origin/main", "baked").split()
    return {n: hashlib.sha256(subprocess.run(["git", "-C", str(demo.work), "show", f"origin/main:{n}"],
                                             capture_output=True, check=True).stdout).hexdigest()
            for n in names if n.endswith(".exr")}


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process so far (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Farm:
    """One demo farm of the benchmark: its scheduler runs with ``env``."""

    def __init__(self, root: Path, env: dict[str, str]):
        from ..demo import DemoFarm, git

        self.demo = DemoFarm(root, zones=ZONES, samples=SAMPLES, workers=2, log=lambda s: None)
        self.demo.make_repo()
        self.first = git(self.demo.work, "rev-parse", "HEAD")
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)  # DemoFarm.start passes its environment to the scheduler
        try:
            self.demo.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        self.started = time.time()  # both farms bake their first start at once: measured from each one's start
        self.rows: list[tuple[dict, dict]] = []
        self.cpu: list[float] = []  # the scheduler's CPU seconds of each round
        self.first_s = 0.0
        self.rec0: dict = {}

    def first_start(self) -> None:
        self.rec0 = self.demo.wait_checkin(self.first, progress=False)
        self.first_s = self.rec0["at"] - self.started

    def round(self, r: int) -> None:
        from bakefarm.zones import load_zone

        from ..demo import git, move_building, turn_sun

        demo = self.demo
        git(demo.work, "pull", "-q", "--no-rebase", "origin", "main")
        zdir = demo.work / "zones" / ZONES[0]
        b = load_zone(zdir).bounds
        move_building(zdir / "geometry" / "buildings.glb", 4.0 + r, (b.x0, b.z0, b.x1, b.z1))
        turn_sun(demo.work / "zones" / ZONES[1] / "lighting" / "dawn.toml", 25.0 + 5 * r)
        git(demo.work, "add", "-A")
        git(demo.work, "commit", "-q", "-m", f"bench edit {r}")
        cpu0 = _cpu_seconds(demo.procs[0].pid)
        git(demo.work, "push", "-q", "origin", "main")
        pushed = time.time()
        sha = git(demo.work, "rev-parse", "HEAD")
        demo.webhook()
        rec = demo.wait_checkin(sha, progress=False)
        self.cpu.append(_cpu_seconds(demo.procs[0].pid) - cpu0)
        self.rows.append((rec, _timing(rec, pushed)))

    def stop(self) -> dict[str, str]:
        from ..demo import git

        self.demo.stop()
        git(self.demo.work, "fetch", "-q", "origin")
        return _textures(self.demo)


def _checkin_parts(rows) -> str:
    """The check-in's parts, medians over the rounds: its fetch, build, LFS upload and push, the
    results fetched and written then, and the rest of the watcher's step (the last product's
    staging, the state)."""
    def med(f) -> float:
        return statistics.median(f(rec, t) for rec, t in rows)

    parts = [f"{part} {med(lambda rec, t, part=part: (rec.get('checkin_parts') or {}).get(part, 0.0)):.3f}"
             for part in ("fetch", "build", "lfs", "push")]
    parts.append(f"results fetched and written then {med(lambda rec, t: rec.get('package_seconds') or 0.0):.3f}"
                 f" (of it waiting for the stager {med(lambda rec, t: rec.get('settle_seconds') or 0.0):.3f})")
    rest = med(lambda rec, t: t["check-in"] - rec.get("checkin_seconds", 0.0) - (rec.get("package_seconds") or 0.0))
    parts.append(f"the rest of the watcher's step (the last product's staging, the state) {rest:.3f}")
    return "The check-in's parts now, median (s): " + ", ".join(parts)


#: the steps of the tail after the last job, in order: (name, the record of the bake where it ends)
TAIL_STEPS = (("the last level stitched, filled, written (stream)", "stream_prepared"),
              ("the assembler picks the bake up", "picked"), ("the stream's step in progress ends", "claimed"),
              ("stored tiles checked", "tiles_checked"),
              ("textures, previews, manifest written", "outputs_written"), ("outputs into the store", "published"),
              ("the bake recorded done", "finished"), ("the watcher sees it", "ready_at"))


def _tail_split(rows) -> str:
    """The critical path after the last job, median over the rounds: the steps of the bake that
    finished last (its assembly's own records, bakefarm.farm.assemble), then the watcher's."""
    split: dict[str, list[float]] = {}
    for rec, _ in rows:
        bakes = [b for b in rec.get("bakes", {}).values() if (b.get("timings") or {}).get("finished")]
        if not bakes:
            continue
        last = max(bakes, key=lambda b: b["timings"]["finished"])
        t = dict(last["timings"], ready_at=last.get("ready_at"))
        jobs_done = max(b["timings"].get("jobs_done") or 0 for b in bakes)
        prev = jobs_done
        for name, key in TAIL_STEPS:
            at = t.get(key)
            if not at:
                continue
            split.setdefault(name, []).append(max(0.0, at - prev))
            prev = max(prev, at)
        split.setdefault("the check-in (staging the last product, fetch, commit, push)", []).append(rec["at"] - prev)
    if not split:
        return "The tail's split: not recorded by this scheduler"
    return ("The critical path after the last job (the bake that finished last; median of the rounds, s): "
            + ", ".join(f"{name} {statistics.median(v):.3f}" for name, v in split.items()))


def _tails(rows) -> list[float]:
    """Each bake's assembly after its own last job (seconds), over all rounds."""
    out = []
    for rec, _ in rows:
        for b in rec.get("bakes", {}).values():
            t = b.get("timings") or {}
            if t.get("jobs_done") and t.get("finished"):
                out.append(t["finished"] - t["jobs_done"])
    return out


def _table(rows) -> list[str]:
    med = {p: statistics.median(timing[p] for _, timing in rows) for p in PARTS}
    lines = ["| round | " + " | ".join(PARTS) + " | total / baking |", "|---|" + "---:|" * (len(PARTS) + 1)]
    for i, (_, timing) in enumerate(rows):
        lines.append(f"| {i + 1} | " + " | ".join(_f(timing[p]) for p in PARTS)
                     + f" | {timing['total'] / timing['baking']:.2f} |")
    ratio = statistics.median(timing["total"] / timing["baking"] for _, timing in rows)
    lines.append("| median | " + " | ".join(_f(med[p]) for p in PARTS) + f" | {ratio:.2f} |")
    return lines


def _replay(root: Path, zone_dir: Path, tiles: Path, env: dict[str, str], *, stream: bool, threads: int | None,
            reverse: bool) -> float:
    """Seconds from the last tile's upload to the last of a zone's products assembled, on an
    in-process farm (SQLite, local store) whose "worker" uploads ``tiles`` (a local bake's)
    one by one, each after the scheduler handled the one before (as tiles land on a farm)."""
    from bakefarm.farm.assemble import Assembler
    from bakefarm.farm.submit import BakeSpec, submit
    from bakefarm.queue.db import make_engine, migrate
    from bakefarm.queue.machine import Farm, FarmConfig
    from bakefarm.store import LocalStore

    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    engine = make_engine(root / "q.db")
    migrate(engine)
    farm = Farm(engine, FarmConfig(lease_seconds=3600, max_attempts=3, blocklist_after=2))
    store = LocalStore(root / "store")
    files = [{"path": p.relative_to(zone_dir).as_posix(), "sha256": store.put_file(p)}
             for p in sorted(zone_dir.rglob("*")) if p.is_file()]
    bakes = [submit(farm, store, root / "zones", BakeSpec(zone=zone_dir.name, product=product, files=files,
                                                           tod="noon", quality="preview", samples=SAMPLES,
                                                           source="commit")).bake_id
             for product in ("irradiance", "ao", "height")]
    asm = Assembler(farm, store, root / "zones", root / "results", threads=threads, stream=stream)
    asm.start()
    try:
        worker, _ = farm.register_worker("bench", "host", "bench", 1)
        grants = []
        while (g := farm.lease(worker)) is not None:
            grants.append(g)
        for g in reversed(grants) if reverse else grants:
            tile = tiles / f"{g.job['job_id']}.exr"
            t_last = time.perf_counter()
            _, finished = farm.complete(worker, g.lease_id, store.put_file(tile), tile.stat().st_size)
            if finished:
                asm.kick()
            elif asm.streamer is not None:
                asm.streamer.drain()
            time.sleep(0.01)
        while any(farm.bake_row(b)["state"] not in ("done", "failed") for b in bakes):
            time.sleep(0.005)
        took = time.perf_counter() - t_last
        assert all(farm.bake_row(b)["state"] == "done" for b in bakes), [farm.bake_row(b)["message"] for b in bakes]
    finally:
        asm.stop()
        engine.dispose()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return took


def _assembly_tail(workdir: Path, zone_dir: Path) -> list[str]:
    """All products of one 512 zone x time of day after the last tile, old and new assembly, tiles
    in plan order (the last lands in the smallest level) and reversed (the last lands in level 0)."""
    from bakefarm.bake import bake

    local = bake(zone_dir, "noon", workdir / "tail-bake", quality="preview", samples=SAMPLES, progress=False)
    tiles = local.out_dir / "tiles"
    lines = ["| tiles land | assembly before (s) | now (s) | before / now |", "|---|---:|---:|---:|"]
    for reverse in (False, True):
        times = {}
        for name, env, stream, threads in (("before", REFERENCE_ENV, False, 1), ("now", {}, True, None)):
            times[name] = statistics.median(
                _replay(workdir / f"tail-{name}-{reverse}-{i}", zone_dir, tiles, env, stream=stream, threads=threads,
                        reverse=reverse) for i in range(3))
        what = "last tile in level 0 (reversed)" if reverse else "in plan order (last tile in the top level)"
        lines.append(f"| {what} | {times['before']:.3f} | {times['now']:.3f} | "
                     f"{times['before'] / times['now']:.1f} |")
    return lines


#: ``BAKEFARM_BENCH_VCS_BASE=<a source tree>`` (e.g. ``git archive <commit> scheduler services``
#: unpacked): the middle farm runs that tree's scheduler instead of this one's with
#: ``NO_PUSH_AHEAD_ENV``, as the check-in was at that commit
BASE_ENV = "BAKEFARM_BENCH_VCS_BASE"
#: ``BAKEFARM_BENCH_VCS_TAIL=0``: leave out the in-process assembly replays (several minutes on a busy machine)
TAIL_ENV = "BAKEFARM_BENCH_VCS_TAIL"
#: ``BAKEFARM_BENCH_VCS_REFERENCE=0``: no farm as before issue 14 (the middle farm is then the
#: "before" of the assembly lines); ``BAKEFARM_BENCH_VCS_ROUNDS=N``: N rounds instead of ``ROUNDS``
REFERENCE_FARM_ENV = "BAKEFARM_BENCH_VCS_REFERENCE"
ROUNDS_ENV = "BAKEFARM_BENCH_VCS_ROUNDS"


def _farms() -> tuple[tuple[str, dict[str, str]], ...]:
    """The farms of the benchmark, side by side, round by round: (name, scheduler environment)."""
    base = os.environ.get(BASE_ENV)
    middle = ((f"previous commit (the tree at {base})", {"PYTHONPATH": f"{base}/scheduler:{base}/services"})
              if base else ("no push ahead", NO_PUSH_AHEAD_ENV))
    before = (("before issue 14", REFERENCE_ENV),) if os.environ.get(REFERENCE_FARM_ENV) != "0" else ()
    return (*before, middle, ("now", {}))


def run(workdir: Path) -> str:
    spec = _farms()
    rounds = int(os.environ.get(ROUNDS_ENV) or ROUNDS)
    load_start = _load()
    farms = [_Farm(workdir / f"farm{i}", env) for i, (_, env) in enumerate(spec)]
    textures: list[dict[str, str]] = []
    try:
        for f in farms:
            f.first_start()
        for r in range(rounds):  # interleaved, so a change of the machine's load hits all alike
            for f in farms:
                f.round(r)
    finally:
        for f in farms:
            textures.append(f.stop())
    load_end = _load()
    ref, new = farms[0], farms[-1]
    rows = new.rows
    products = rows[-1][0]["products"]
    baseline = _local_baseline(new.demo.work, products, SAMPLES)
    load_mid = _load()
    tail = (_assembly_tail(workdir, new.demo.work / "zones" / ZONES[0]) if os.environ.get(TAIL_ENV) != "0"
            else [f"(not measured in this run: {TAIL_ENV}=0)"])
    load_tail = _load()

    meds = [{p: statistics.median(timing[p] for _, timing in f.rows) for p in PARTS} for f in farms]
    med_ref, med_mid, med = meds[0], meds[-2], meds[-1]
    ratios = [statistics.median(timing["total"] / timing["baking"] for _, timing in f.rows) for f in farms]
    overhead = statistics.median(timing["total"] - timing["baking"] for _, timing in rows)
    vcs_only = statistics.median(timing["detection"] + timing["planning"] + timing["check-in"] + timing["waiting"]
                                 for _, timing in rows)
    ratio = statistics.median(timing["total"] for _, timing in rows) / baseline
    same = all(t == textures[0] for t in textures)
    tails_ref, tails = _tails(ref.rows), _tails(new.rows)
    summary = ["| median of the rounds | " + " | ".join(PARTS) + " | total / baking |",
               "|---|" + "---:|" * (len(PARTS) + 1)]
    for (name, env), m, q in zip(spec, meds, ratios, strict=True):
        label = f"{name} (`{' '.join(f'{k}={v}' for k, v in env.items())}`)" if env else name
        summary.append(f"| {label} | " + " | ".join(_f(m[p]) for p in PARTS) + f" | {q:.3f} |")
    lines = [
        "## Commit-triggered rebakes (bakefarm_tools.bench.vcs)",
        "",
        f"{os.cpu_count()} cores, load average (1, 5, 15 min) {load_start} at the start, {load_end} after the "
        f"rounds, {load_mid} after the local baseline; zones {', '.join(ZONES)} of the examples (512 texels, "
        f"9 levels) at {SAMPLES} samples a texel; the scheduler with the watcher, 2 local workers.  The demo edit "
        f"({len(products)} products: {', '.join(products)}) pushed and announced by a signed webhook, {rounds} "
        f"rounds (seconds) on {len(spec)} farms side by side, round by round: "
        + "; ".join(f"*{name}*" + (f" (`{' '.join(f'{k}={v}' for k, v in env.items())}`)" if env else "")
                    for name, env in spec)
        + ".  Before issue 14: one bake assembled at a time, nothing streamed, slices read back, matplotlib "
        f"previews, every object sent by the check-in's push; {spec[-2][0]}: the assembly of now (streamed, "
        "parallel, numpy previews), every object sent by the check-in's push; now: each product's objects "
        "pushed to a staging ref of the remote when it is ready while others still bake, so the check-in's "
        "push sends the commit, its trees and the manifests.",
        "",
        *summary,
        "",
        f"First start (all {len(ref.rec0['products'])} products, the farms at once): "
        + ", ".join(f"{name} {f.first_s:.1f} s" for (name, _), f in zip(spec, farms, strict=True)) + ".",
        "",
        *[line for (name, _), f in zip(spec, farms, strict=True) for line in (f"{name}:", "", *_table(f.rows), "")],
        f"Assembly after the last tile, median: {med_ref['assembly']:.2f} s {spec[0][0]}, {med['assembly']:.2f} s "
        f"now ({med_ref['assembly'] / max(med['assembly'], 1e-9):.1f} x); each bake's own assembly after its last "
        f"job, median (largest): {statistics.median(tails_ref):.2f} ({max(tails_ref):.2f}) s before, "
        f"{statistics.median(tails):.2f} ({max(tails):.2f}) s now, over {len(tails)} bakes; the scheduler's CPU "
        f"a round, median: " + ", ".join(f"{name} {statistics.median(f.cpu):.2f} s"
                                         for (name, _), f in zip(spec, farms, strict=True))
        + f"; check-in (the last product ready to the branch moved) {med_mid['check-in']:.2f} s {spec[-2][0]}, "
        f"{med['check-in']:.2f} s now, of which the push {_f(med_mid['push'])} -> {_f(med['push'])} s"
        "; commit to check-in " + " -> ".join(f"{m['total']:.2f}" for m in meds) + " s.  "
        f"{_checkin_parts(rows)}.  {_tail_split(rows)}.  The "
        "checked-in textures of the farms "
        + ("are byte-identical" if same else "DIFFER")
        + f" ({len(textures[-1])} EXR files at the head of each remote).",
        "",
        f"All three products of {ZONES[0]} at noon (512 texels, 9 levels) assembled after the last "
        "tile, on a farm in this process (SQLite, local store, no workers: the tiles of a local bake uploaded one "
        "by one, each after the scheduler handled the one before), median of 3 replays each, load average "
        f"{load_tail} after them:",
        "",
        *tail,
        "",
        "detection: push to fetch (webhook; polling adds up to the poll interval); planning: fetch to the "
        "bakes queued (walk, zone materialisation, validation, hashing, blob upload, job planning); baking: "
        "bakes queued to their last job done (leases, workers, uploads); assembly: last job to the last "
        "bake assembled (what is left of stitch, fill, mip-packed textures, previews after the last tile); "
        "check-in: the last product ready to the branch moved (results fetched from the store and written "
        "into the mirror, the commit built on the fetched head, pushed); push: the check-in's `git push` "
        "alone; ahead: the watcher's time on products ready before the last (fetched, written, pushed to "
        "the staging ref), summed over them, while the rest baked -- not on the critical path; "
        "waiting: the watcher's poll gaps between those.",
        "",
        f"Farm overhead now, median of the rounds: everything but baking (total - baking) {overhead:.2f} s = "
        f"{overhead / med['baking']:.2f} of the baking time, of which the watcher's own part (detection + "
        f"planning + check-in + waiting) {vcs_only:.2f} s = {vcs_only / med['baking']:.3f} and the rest the "
        f"assembly tail.  Commit-to-check-in {med['total']:.2f} s against `bakefarm bake` of the same "
        f"products on this machine (which assembles too) {baseline:.2f} s: ratio {ratio:.2f}.",
    ]
    return "\n".join(lines)
