"""Artist turnaround: wall time from ``bakefarm preview`` to its first result in the working copy,
for a 64 x 64 m region and for the whole zone, at preview quality (issue 11).

The demo's setup (bakefarm_tools.demo) with the 512 m example zone (downtown: 512 texels, 9
levels, 3 times of day): a bare remote, the scheduler with the watcher (SQLite, local store) and
2 local workers; the farm's first check-in is the base.  An artist (a real artist token, made by
``bakefarm artist add``) clones the remote and moves a building; then ``bakefarm preview`` runs as
a child process in the clone, ``ROUNDS`` times with a region around the moved building and
``ROUNDS`` times for the whole zone, alternating, each after another move (nothing is a cache
hit).  The clock starts when the process is started and stops at each ``wrote ...`` line (the
file is in place by then: results are written atomically before the line is printed).
Baseline in the same run: ``bakefarm bake`` of the same products of the edited zone on this
machine with all cores.
"""

from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

NAME = "preview"
ZONE = "downtown"
REGION_SIDE = 64.0  # metres
ROUNDS = 3
_MOVED = re.compile(r"at x=(-?\d+), z=(-?\d+) moved (\d+) m (east|west|south|north)")
_STEP = {"east": (1, 0), "west": (-1, 0), "south": (0, 1), "north": (0, -1)}


def _region_around(moved: str, bounds) -> tuple[float, float, float, float]:
    """A REGION_SIDE square centred on where the building now stands, kept inside the zone."""
    m = _MOVED.search(moved)
    if m is None:
        raise RuntimeError(f"cannot tell where the building went from {moved!r}")
    dx, dz = _STEP[m[4]]
    cx, cz = float(m[1]) + dx * float(m[3]), float(m[2]) + dz * float(m[3])
    h = REGION_SIDE / 2
    cx = min(max(cx, bounds.x0 + h), bounds.x1 - h)
    cz = min(max(cz, bounds.z0 + h), bounds.z1 - h)
    return cx - h, cz - h, cx + h, cz + h


def _iso(text: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(text.replace("Z", "+00:00")).timestamp()


def _phases(url: str, started: float, wrote_line: str, wrote_at: float) -> dict:
    """Where the first result's time went, from the farm's own record of its bake (same clock:
    one machine): the CLI until the bake exists, the wait for a worker, baking (first lease to
    last job's end), assembly, and download + write into the working copy."""
    import httpx

    prefix = re.search(r"bake ([0-9a-f]{8})", wrote_line)[1]
    bakes = httpx.get(f"{url}/api/v1/bakes?limit=200", timeout=30).json()
    bake_id = next(b["bake_id"] for b in bakes if b["bake_id"].startswith(prefix))
    d = httpx.get(f"{url}/api/v1/bakes/{bake_id}", timeout=30).json()
    leased = min(_iso(a["started_at"]) for a in d["attempts"])
    ended = max(_iso(a["ended_at"]) for a in d["attempts"] if a["ended_at"])
    created, finished = _iso(d["created_at"]), _iso(d["finished_at"])
    return {"cli": created - started, "wait": leased - created, "baking": ended - leased,
            "assembly": finished - ended, "landing": wrote_at - finished, "jobs": d["jobs"]}


def _timed_preview(clone: Path, env: dict, *args: str) -> dict:
    """Run ``bakefarm preview ARGS`` in the clone: seconds to the first and the last result, the
    files it wrote, what it uploaded (its own lines) and where the first result's time went."""
    started = time.time()
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "bakefarm.cli", "preview", *args], cwd=str(clone), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
    wrote, lines = [], []
    for line in proc.stdout:
        lines.append(f"{time.perf_counter() - t0:6.2f}  {line.rstrip()}")
        if line.startswith("wrote "):
            wrote.append(time.perf_counter() - t0)
    rc = proc.wait()
    total = time.perf_counter() - t0
    if rc != 0 or not wrote:
        raise RuntimeError(f"bakefarm preview {' '.join(args)} exited {rc}:\n" + "\n".join(lines[-20:]))
    uploads = next((ln[8:] for ln in lines if "uploaded" in ln), "")
    first_line = next(ln for ln in lines if ln[8:].startswith("wrote "))
    return {"first": wrote[0], "last": wrote[-1], "total": total, "results": len(wrote), "uploads": uploads,
            "lines": lines, "phases": _phases(env["BAKEFARM_SERVER"], started, first_line, started + wrote[0])}


def _local_baseline(zone_dir: Path, tods: list[str], out: Path) -> float:
    """Wall time of ``bakefarm bake`` of every product of the edited zone (all cores)."""
    from bakefarm.bake import bake

    t0 = time.perf_counter()
    for i, tod in enumerate(tods):
        products = ("irradiance",) if i else ("irradiance", "ao", "height")
        bake(zone_dir, tod, out / f"baseline-{i}", quality="preview", products=products, progress=False)
    return time.perf_counter() - t0


def run(workdir: Path) -> str:
    from bakefarm.zones import load_zone

    from ..demo import DemoFarm, git, move_building

    load0 = os.getloadavg()
    demo = DemoFarm(workdir / "demo", zones=[ZONE], samples=16, workers=2, log=lambda s: None)
    demo.make_repo()
    rows: list[tuple[str, str, dict]] = []
    try:
        demo.start()
        t0 = time.time()
        demo.wait_checkin(git(demo.work, "rev-parse", "HEAD"), progress=False)
        first_checkin = time.time() - t0
        token = subprocess.run([sys.executable, "-m", "bakefarm.cli", "artist", "add", "bench-artist", "--data",
                                str(demo.data)], check=True, capture_output=True, text=True).stdout.strip()
        clone = workdir / "artist"
        git(workdir, "clone", "-q", str(demo.remote), str(clone))
        env = {**os.environ, "BAKEFARM_SERVER": demo.url, "BAKEFARM_ARTIST_TOKEN": token}
        zone_dir = clone / "zones" / ZONE
        bounds = load_zone(zone_dir).bounds
        for r in range(ROUNDS):
            for kind in ("region", "zone"):
                moved = move_building(zone_dir / "geometry" / "buildings.glb", 4.0 + r + (0.5 if kind == "zone" else 0),
                                      (bounds.x0, bounds.z0, bounds.x1, bounds.z1))
                args = ["--quality", "preview"]
                if kind == "region":
                    region = _region_around(moved, bounds)
                    args += ["--region", ",".join(f"{v:g}" for v in region)]
                rows.append((kind, moved, _timed_preview(clone, env, *args)))
        tods = sorted(p.stem for p in (zone_dir / "lighting").glob("*.toml"))
    finally:
        demo.stop()
    baseline = _local_baseline(zone_dir, tods, workdir)

    def med(kind: str, field: str) -> float:
        return statistics.median(t[field] for k, _, t in rows if k == kind)

    lines = [
        "## Artist turnaround (bakefarm_tools.bench.preview)",
        "",
        f"{os.cpu_count()} cores, load average {load0[0]:.2f} at the start; zone {ZONE} of the examples "
        f"({bounds.x1 - bounds.x0:.0f} m, 512 texels, 9 levels, {len(tods)} times of day); the scheduler with "
        f"the watcher, 2 local workers; the farm's first check-in (the base) took {first_checkin:.1f} s.  "
        f"An artist moves a building and runs `bakefarm preview` at preview quality: every changed product "
        f"({rows[0][2]['results']} results), with a {REGION_SIDE:.0f} x {REGION_SIDE:.0f} m `--region` around "
        f"the building or for the whole zone (seconds from the command's start):",
        "",
        "| round | what | first result | last result | command ends | uploads |",
        "|---|---|---:|---:|---:|---|",
    ]
    for i, (kind, _moved, t) in enumerate(rows):
        lines.append(f"| {i // 2 + 1} | {kind} | {t['first']:.2f} | {t['last']:.2f} | {t['total']:.2f} | "
                     f"{t['uploads'] or '-'} |")
    for kind in ("region", "zone"):
        lines.append(f"| median | {kind} | {med(kind, 'first'):.2f} | {med(kind, 'last'):.2f} | "
                     f"{med(kind, 'total'):.2f} | |")
    aim = "reached" if med("region", "first") <= 5.0 else "not reached"
    lines += [
        "",
        f"Baseline: `bakefarm bake` of the same products of the edited zone on this machine (all cores) "
        f"{baseline:.2f} s.  Region: first result {med('region', 'first'):.2f} s "
        f"(ratio {med('region', 'first') / baseline:.2f} of the baseline), every result "
        f"{med('region', 'last'):.2f} s; whole zone: first {med('zone', 'first'):.2f} s, every result "
        f"{med('zone', 'last'):.2f} s (ratio {med('zone', 'last') / baseline:.2f}).  The aim, <= 5 s to the "
        f"region's first result, is {aim}.",
    ]
    phase_names = ("cli", "wait", "baking", "assembly", "landing")
    lines += ["", "Where the first result's time goes (median of the rounds, seconds; from the farm's record of "
              "that bake): cli = command start to the bake created (git, hashing, upload, submit), wait = to "
              "its first lease, baking = first lease to its last job's end, assembly, landing = download and "
              "write into the working copy:", "",
              "| what | jobs | " + " | ".join(phase_names) + " |", "|---|---:|" + "---:|" * len(phase_names)]
    for kind in ("region", "zone"):
        ph = [t["phases"] for k, _, t in rows if k == kind]
        lines.append(f"| {kind} | {ph[0]['jobs']} | "
                     + " | ".join(f"{statistics.median(p[n] for p in ph):.2f}" for n in phase_names) + " |")
    first_region = next(t for k, _, t in rows if k == "region")
    lines += ["", "Round 1's region preview, its own output (seconds from the command's start):", "", "```",
              *first_region["lines"], "```"]
    return "\n".join(lines)
