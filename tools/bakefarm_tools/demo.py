"""``make demo``: commit-triggered rebakes end to end, with the real farm (``python -m bakefarm_tools.demo``).

1. writes the example asset repository (``bakefarm examples create``) as a bare "remote"
   (``DIR/remote.git``) plus a working clone (``DIR/work``), one commit by "Ada Artist";
2. starts the farm watching the remote: ``bakefarm serve`` (SQLite, local blob store) with the
   watcher inside (``BAKEFARM_VCS_*``), and ``bakefarm worker --count 2``;
3. waits for the first check-in (every product of the tree: the farm bakes what has no result);
4. makes an edit as a user would: moves a building in one zone (its geometry) and turns the sun
   of one time of day in another zone, commits, pushes, and tells the farm with a signed
   GitHub-style webhook;
5. waits for the check-in of exactly those products, pulls, and prints the log of the
   resulting commits, the files each check-in changed, where the previews are, and the
   commit-to-check-in latency split into detection, planning, baking, assembly and check-in.

Bakes use quality ``preview`` with ``--samples`` (default 4) so the whole demo takes minutes,
not hours; ``--zones`` picks which example zones go into the repository.
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["move_building", "turn_sun", "DemoFarm", "main"]

ARTIST = {"GIT_AUTHOR_NAME": "Ada Artist", "GIT_AUTHOR_EMAIL": "ada@example.com",
          "GIT_COMMITTER_NAME": "Ada Artist", "GIT_COMMITTER_EMAIL": "ada@example.com",
          "GIT_CONFIG_NOSYSTEM": "1", "GIT_TERMINAL_PROMPT": "0"}
FARM_NAME, FARM_EMAIL = "bakefarm", "bakefarm@demo.invalid"
WORKER_TOKEN, SUBMIT_TOKEN, HOOK_SECRET = "demo-worker-token", "demo-submit-token", "demo-webhook-secret"


# --------------------------------------------------------------------------- edits


def move_building(glb: Path, shift: float = 6.0, bounds: tuple[float, float, float, float] | None = None) -> str:
    """Move one building of a glTF file sideways by ``shift`` metres; returns what moved.

    A building is a cluster of closed solids (triangles connected through shared vertex
    positions, and solids whose boxes touch).  The tallest building that can move along x or z
    without touching another one (0.5 m clearance) and stays inside ``bounds`` is moved.
    """
    import pygltflib

    g = pygltflib.GLTF2().load(str(glb))
    blob = bytearray(g.binary_blob())
    prims = []
    for m in g.meshes:
        for p in m.primitives:
            pa, ia = g.accessors[p.attributes.POSITION], g.accessors[p.indices]
            pv, iv = g.bufferViews[pa.bufferView], g.bufferViews[ia.bufferView]
            pos = np.frombuffer(blob, "<f4", pa.count * 3, (pv.byteOffset or 0) + (pa.byteOffset or 0)).reshape(-1, 3)
            dt = {5125: "<u4", 5123: "<u2", 5121: "u1"}[ia.componentType]
            idx = np.frombuffer(blob, dt, ia.count, (iv.byteOffset or 0) + (ia.byteOffset or 0)).reshape(-1, 3)
            prims.append((p, pa, pv, pos.copy(), idx.astype(np.int64)))
    # connected triangles (shared positions) -> solids
    tri_pos = np.concatenate([pos[idx] for _, _, _, pos, idx in prims])  # (T, 3, 3)
    keys = np.round(tri_pos.reshape(-1, 3) * 64).astype(np.int64)
    _, vid = np.unique(keys, axis=0, return_inverse=True)
    vid = vid.reshape(-1, 3)
    parent = np.arange(vid.max() + 1)

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b, c in vid:
        ra, rb, rc = find(a), find(b), find(c)
        parent[rb] = ra
        parent[find(rc)] = ra
    comp = np.array([find(v) for v in vid[:, 0]])
    labels = {c: i for i, c in enumerate(np.unique(comp))}
    comp = np.array([labels[c] for c in comp])
    n = len(labels)
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    for t in range(len(comp)):
        c = comp[t]
        lo[c] = np.minimum(lo[c], tri_pos[t].min(axis=0))
        hi[c] = np.maximum(hi[c], tri_pos[t].max(axis=0))
    # solids whose boxes touch are one building
    bparent = list(range(n))

    def bfind(a):
        while bparent[a] != a:
            bparent[a] = bparent[bparent[a]]
            a = bparent[a]
        return a

    order = np.argsort(lo[:, 0])
    for ii, a in enumerate(order):
        for b in order[ii + 1:]:
            if lo[b, 0] > hi[a, 0] + 1e-3:
                break
            if np.all(lo[a] <= hi[b] + 1e-3) and np.all(lo[b] <= hi[a] + 1e-3):
                bparent[bfind(b)] = bfind(a)
    build = np.array([bfind(c) for c in range(n)])
    groups = {b: np.nonzero(build == b)[0] for b in np.unique(build)}
    boxes = {b: (lo[ids].min(axis=0), hi[ids].max(axis=0)) for b, ids in groups.items()}
    ground_like = [b for b, (low, high) in boxes.items() if high[1] - low[1] < 1.0]

    def free(b, d):
        low, high = boxes[b]
        l2, h2 = low + d, high + d
        if bounds is not None:
            x0, z0, x1, z1 = bounds
            if l2[0] < x0 + 8 or h2[0] > x1 - 8 or l2[2] < z0 + 8 or h2[2] > z1 - 8:
                return False
        for o, (ol, oh) in boxes.items():
            if o == b or o in ground_like:
                continue
            if np.all(l2[[0, 2]] < oh[[0, 2]] + 0.5) and np.all(ol[[0, 2]] < h2[[0, 2]] + 0.5):
                return False
        return True

    cands = sorted(boxes, key=lambda b: -(boxes[b][1][1]))
    for b in cands:
        low, high = boxes[b]
        if high[1] - max(low[1], 0.0) < 6.0 or (high[0] - low[0]) * (high[2] - low[2]) > 2500:
            continue
        for d in ([shift, 0, 0], [-shift, 0, 0], [0, 0, shift], [0, 0, -shift]):
            d = np.array(d, dtype=np.float64)
            if free(b, d):
                break
        else:
            continue
        break
    else:
        raise RuntimeError(f"{glb}: no building can move by {shift} m without touching another")
    moved = set(groups[b])
    # translate the vertices of the building's triangles, primitive by primitive
    t0 = 0
    for _p, pa, pv, pos, idx in prims:
        sel = np.isin(comp[t0:t0 + len(idx)], list(moved))
        t0 += len(idx)
        if not sel.any():
            continue
        verts = np.unique(idx[sel].reshape(-1))
        pos[verts] += d.astype(np.float32)
        off = (pv.byteOffset or 0) + (pa.byteOffset or 0)
        blob[off:off + pos.nbytes] = pos.astype("<f4").tobytes()
        pa.min = [float(x) for x in pos.min(axis=0)]
        pa.max = [float(x) for x in pos.max(axis=0)]
    g.set_binary_blob(bytes(blob))
    glb.write_bytes(b"".join(g.save_to_bytes()))
    low, high = boxes[b]
    centre = (low + high) / 2
    return (f"the {high[1]:.0f} m building at x={centre[0]:.0f}, z={centre[2]:.0f} moved "
            f"{abs(d).max():.0f} m {'east' if d[0] > 0 else 'west' if d[0] < 0 else 'south' if d[2] > 0 else 'north'}")


def turn_sun(lighting: Path, degrees: float = 40.0) -> str:
    text = lighting.read_text()
    m = re.search(r"^azimuth\s*=\s*([-0-9.]+)", text, re.M)
    if not m:
        raise RuntimeError(f"{lighting}: no sun azimuth")
    old = float(m.group(1))
    new = (old + degrees + 180.0) % 360.0 - 180.0
    lighting.write_text(text[:m.start(1)] + f"{new:g}" + text[m.end(1):])
    return f"sun azimuth {old:g} -> {new:g} degrees"


# --------------------------------------------------------------------------- the farm


def git(cwd, *args, check=True) -> str:
    env = {**os.environ, **ARTIST}
    r = subprocess.run(["git", *args], cwd=str(cwd), env=env, capture_output=True, text=True)
    if check and r.returncode != 0:
        raise RuntimeError(f"git {' '.join(args)}: {r.stderr.strip()}")
    return r.stdout.strip()


class DemoFarm:
    """The demo's repository and farm processes (also driven by the benchmark)."""

    def __init__(self, root: Path, *, zones: list[str] | None = None, samples: int = 4,
                 quality: str = "preview", workers: int = 2, threads: int | None = None, worker: str | None = None,
                 log=print):
        self.root = Path(root).absolute()
        self.zones = zones
        self.samples = samples
        self.quality = quality
        self.n_workers = workers
        self.threads = threads
        self.worker = worker
        self.log = log
        self.remote = self.root / "remote.git"
        self.work = self.root / "work"
        self.data = self.root / "farm"
        self.procs: list[subprocess.Popen] = []
        self.url: str | None = None

    # ------------------------------------------------------------------ repository
    def make_repo(self) -> None:
        from .examples import create_examples

        if self.root.exists():
            shutil.rmtree(self.root)
        self.root.mkdir(parents=True)
        git(self.root, "init", "-q", "--bare", "-b", "main", str(self.remote))
        git(self.root, "clone", "-q", str(self.remote), str(self.work))
        create_examples(self.work)
        if self.zones:
            for z in (self.work / "zones").iterdir():
                if z.name not in self.zones:
                    shutil.rmtree(z)
        (self.work / ".gitattributes").write_text("*.glb binary\n*.exr binary\n*.png binary\n")
        git(self.work, "add", "-A")
        git(self.work, "commit", "-q", "-m", "Example zones")
        git(self.work, "push", "-q", "origin", "main")

    # ------------------------------------------------------------------ processes
    def start(self) -> None:
        env = {**os.environ, "BAKEFARM_VCS_REPO": "file://" + str(self.remote), "BAKEFARM_VCS_BRANCH": "main",
               "BAKEFARM_VCS_POLL_INTERVAL_S": "5", "BAKEFARM_VCS_QUALITY": self.quality,
               "BAKEFARM_VCS_SAMPLES": str(self.samples), "BAKEFARM_VCS_AUTHOR_NAME": FARM_NAME,
               "BAKEFARM_VCS_AUTHOR_EMAIL": FARM_EMAIL, "BAKEFARM_VCS_GITHUB_SECRET": HOOK_SECRET,
               "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN}
        if self.worker:
            env["BAKEFARM_WORKER"] = self.worker
        ready = self.root / "ready"
        ready.unlink(missing_ok=True)
        serve_log = open(self.root / "serve.log", "ab")
        self.procs.append(subprocess.Popen(
            [sys.executable, "-m", "bakefarm.cli", "serve", "--port", "0", "--data", str(self.data),
             "--worker-token", WORKER_TOKEN, "--submit-token", SUBMIT_TOKEN, "--log-level", "INFO",
             "--heartbeat-interval", "1", "--ready-file", str(ready)],
            env=env, stdout=serve_log, stderr=subprocess.STDOUT))
        deadline = time.monotonic() + 60
        while not ready.exists():
            if self.procs[0].poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the scheduler did not start; see {self.root / 'serve.log'}")
            time.sleep(0.05)
        self.url = ready.read_text().strip()
        threads = self.threads or max(1, (os.cpu_count() or 2) // self.n_workers)
        worker_log = open(self.root / "workers.log", "ab")
        (self.root / "worker-cache").mkdir(exist_ok=True)
        self.procs.append(subprocess.Popen(
            [sys.executable, "-m", "bakefarm.cli", "worker", "--count", str(self.n_workers), "--server", self.url,
             "--", "--cache", str(self.root / "worker-cache"), "--threads", str(threads), "--wait", "2"],
            env=env, stdout=worker_log, stderr=subprocess.STDOUT))

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in reversed(self.procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        self.procs = []

    # ------------------------------------------------------------------ talking to it
    def get(self, path: str):
        import httpx

        return httpx.get(self.url + "/api/v1" + path, timeout=30).json()

    def webhook(self) -> dict:
        import httpx

        body = json.dumps({"ref": "refs/heads/main", "after": git(self.work, "rev-parse", "HEAD"),
                           "repository": {"full_name": "studio/assets", "clone_url": "file://" + str(self.remote)}}
                          ).encode()
        sig = "sha256=" + hmac.new(HOOK_SECRET.encode(), body, hashlib.sha256).hexdigest()
        r = httpx.post(self.url + "/api/v1/vcs/webhook", content=body,
                       headers={"X-GitHub-Event": "push", "X-Hub-Signature-256": sig}, timeout=30)
        r.raise_for_status()
        return r.json()

    def wait_checkin(self, source: str, timeout: float = 3600.0, progress: bool = True) -> dict:
        """Wait until the watcher checked in ``source`` and nothing is in flight."""
        deadline = time.monotonic() + timeout
        last = ""
        while True:
            s = self.get("/vcs/status")
            recs = [r for r in s["checkins"] if r["source_commit"] == source]
            if recs and not s["products"] and not s["groups"]:
                return recs[-1]
            if progress:
                bakes = self.get("/bakes?limit=200")
                active = [b for b in bakes if b["state"] in ("queued", "running", "assembling")]
                line = (f"  {len(s['products'])} products in flight; "
                        + ", ".join(f"{b['zone']}/{b['tod'] + '/' if b['tod'] else ''}{b['product']} "
                                    f"{b['progress']['fraction'] * 100:.0f}%" for b in active[:6]))
                if line != last:
                    self.log(line)
                    last = line
            if time.monotonic() > deadline:
                raise TimeoutError(f"no check-in of {source[:12]} after {timeout:.0f} s")
            time.sleep(0.5)


def latency(rec: dict, pushed_at: float) -> dict:
    """Commit-to-check-in latency split from a check-in record of the watcher (seconds)."""
    bakes = rec.get("bakes", {}).values()
    submitted = min((b["submitted_at"] for b in bakes if b.get("submitted_at")), default=None)
    jobs_done = max((b["timings"].get("jobs_done") or b["timings"].get("finished") or 0 for b in bakes), default=0)
    finished = max((b["timings"].get("finished") or 0 for b in bakes), default=0)
    ready = max((b.get("ready_at") or 0 for b in bakes), default=0)
    planned = rec["detected_at"] + (rec.get("plan_seconds") or 0.0)
    out = {
        "detection": rec["fetched_at"] - pushed_at,
        "planning": (submitted or planned) - rec["fetched_at"],
        "baking": (jobs_done - submitted) if submitted and jobs_done else 0.0,
        "assembly": (finished - jobs_done) if finished and jobs_done else 0.0,
        "check-in": rec["at"] - (ready or finished),
        "total": rec["at"] - pushed_at,
    }
    out["waiting"] = out["total"] - sum(v for k, v in out.items() if k != "total")  # polls between steps
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bakefarm_tools.demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=Path, default=Path("out/demo"))
    ap.add_argument("--zones", default="harbour,oldtown,downtown,delft",
                    help="example zones in the repository (comma-separated)")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--move-zone", default="harbour")
    ap.add_argument("--sun-zone", default="oldtown")
    ap.add_argument("--sun-tod", default="dawn")
    args = ap.parse_args(argv)

    def say(text=""):
        print(text, flush=True)

    zones = [z for z in args.zones.split(",") if z]
    demo = DemoFarm(args.dir, zones=zones, samples=args.samples, workers=args.workers, log=say)
    say(f"== the asset repository: {demo.remote} (bare) and a working clone {demo.work}")
    demo.make_repo()
    first = git(demo.work, "rev-parse", "HEAD")
    say(f"   {first[:12]} {git(demo.work, 'log', '-1', '--format=%s')} ({', '.join(zones)})")
    try:
        say("== the farm: bakefarm serve (SQLite, local store) watching it, bakefarm worker --count "
            f"{args.workers}")
        demo.start()
        say(f"   scheduler {demo.url}; watcher status {demo.url}/api/v1/vcs/status")
        say(f"== first start: the farm bakes every product of the tree ({args.samples} samples a texel)")
        t0 = time.time()
        rec = demo.wait_checkin(first)
        say(f"   checked in {rec['commit'][:12]}: {len(rec['products'])} products in {time.time() - t0:.0f} s")

        say("== an artist's edit")
        git(demo.work, "pull", "-q", "--no-rebase", "origin", "main")
        zdir = demo.work / "zones" / args.move_zone
        from bakefarm.zones import load_zone

        b = load_zone(zdir).bounds
        what1 = move_building(zdir / "geometry" / "buildings.glb", 6.0, (b.x0, b.z0, b.x1, b.z1))
        what2 = turn_sun(demo.work / "zones" / args.sun_zone / "lighting" / f"{args.sun_tod}.toml", 40.0)
        git(demo.work, "add", "-A")
        git(demo.work, "commit", "-q", "-m",
            f"{args.move_zone}: {what1}; {args.sun_zone} {args.sun_tod}: {what2}")
        git(demo.work, "push", "-q", "origin", "main")
        pushed = time.time()
        edit = git(demo.work, "rev-parse", "HEAD")
        say(f"   {edit[:12]} {git(demo.work, 'log', '-1', '--format=%s')}")
        hook = demo.webhook()
        say(f"   pushed; signed webhook -> triggered={hook['triggered']}")
        rec = demo.wait_checkin(edit)
        lat = latency(rec, pushed)
        say(f"   checked in {rec['commit'][:12]}: {', '.join(rec['products'])}")
        expect = {f"{args.move_zone}/{t}/irradiance" for t in ("dawn", "noon", "night")} | \
            {f"{args.move_zone}/ao", f"{args.move_zone}/height", f"{args.sun_zone}/{args.sun_tod}/irradiance"}
        got = set(rec["products"])
        say("   exactly the affected products: " + ("yes" if got == expect else
                                                    f"NO (expected {sorted(expect)}, got {sorted(got)})"))

        git(demo.work, "pull", "-q", "--no-rebase", "origin", "main")
        say()
        say("== git log (first parent) of the watched branch")
        say(git(demo.work, "log", "--first-parent", "--format=%h %an  %s", "main"))
        say()
        say(f"== the check-in of {edit[:12]}")
        say(git(demo.work, "show", "--stat", "--format=%B", rec["commit"]))
        say("== previews (in the working clone, after git pull)")
        for p in sorted((demo.work / "baked").rglob("*.png")):
            rel = p.relative_to(demo.work / "baked")
            if rel.parts[0] in (args.move_zone, args.sun_zone):
                say(f"   {p}")
        say()
        say("== commit-to-check-in latency of the edit (s): " +
            ", ".join(f"{k} {v:.2f}" for k, v in lat.items()))
        say(f"   logs: {demo.root / 'serve.log'}, {demo.root / 'workers.log'}")
        ok = got == expect
    finally:
        demo.stop()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
