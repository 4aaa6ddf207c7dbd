"""Repository growth of the demo with and without Git LFS (docs/results.md, "Git LFS").

    python -m bakefarm_tools.bench.lfs_growth [--dir out/lfs-growth] [--rounds 5] [--samples 4]

The demo's story, twice: the example zones committed by an artist, the farm's first check-in,
then ``--rounds`` edits each rebaked and checked in (round 1 is the demo's edit: a moved
building in harbour and oldtown's dawn sun turned; later rounds turn the sun of harbour's dawn
and noon and oldtown's dawn by 40 degrees). Once in a plain repository (the demo's own: binaries
as git blobs), once in a repository whose ``.gitattributes`` puts ``*.glb``, ``*.exr`` and
``*.png`` in Git LFS (the artist pushes with git-lfs; the farm checks in pointers and stores
objects, bakefarm.vcs.lfs). The farm is the watcher with local bakes (the C++ worker,
``--samples`` a texel); the second run takes every bake from the first's cache (same inputs
hash: LFS does not change what is baked), so both histories hold byte-identical files.

After each check-in: the remote's git objects after ``git gc`` (what every clone downloads),
the LFS store (every version of every object), and what a fresh clone of the branch head
transfers (its pack plus, with LFS, the objects of the head's pointers only).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from bakefarm.vcs.backend import LocalBackend
from bakefarm.vcs.config import VcsConfig
from bakefarm.vcs.lfs import parse_pointer
from bakefarm.vcs.watcher import Watcher

from ..demo import ARTIST, FARM_EMAIL, FARM_NAME, move_building, turn_sun
from ..examples import create_examples

LFS_ATTRIBUTES = "".join(f"{p} filter=lfs diff=lfs merge=lfs -text\n" for p in ("*.glb", "*.exr", "*.png"))
PLAIN_ATTRIBUTES = "*.glb binary\n*.exr binary\n*.png binary\n"  # the demo's own


def git(cwd: Path, *args: str) -> str:
    env = {**os.environ, **ARTIST, "GIT_CONFIG_GLOBAL": "/dev/null"}
    r = subprocess.run(["git", *args], cwd=str(cwd), env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"git {' '.join(args)}: {r.stderr.strip()}")
    return r.stdout.strip()


def dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.exists() else 0


def measure(remote: Path) -> dict:
    git(remote, "gc", "--quiet", "--prune=now")
    stats = dict(line.split(": ", 1) for line in git(remote, "count-objects", "-v").splitlines())
    git_bytes = (int(stats["size-pack"]) + int(stats["size"])) * 1024
    head_lfs = 0
    for line in git(remote, "ls-tree", "-r", "-l", "main").splitlines():
        meta, path = line.split("\t", 1)
        size = meta.split()[3]
        if size != "-" and int(size) <= 1024:
            p = parse_pointer(
                subprocess.run(
                    ["git", "cat-file", "blob", f"main:{path}"], cwd=remote, capture_output=True, check=True
                ).stdout
            )
            head_lfs += p.size if p else 0
    return {
        "git": git_bytes,
        "lfs_store": dir_bytes(remote / "lfs" / "objects"),
        "clone": git_bytes + head_lfs,
        "commits": int(git(remote, "rev-list", "--count", "main")),
    }


def edit(work: Path, round_no: int) -> str:
    if round_no == 1:
        from bakefarm.zones import load_zone

        zdir = work / "zones" / "harbour"
        b = load_zone(zdir).bounds
        what = move_building(zdir / "geometry" / "buildings.glb", 6.0, (b.x0, b.z0, b.x1, b.z1))
        return f"harbour: {what}; oldtown dawn: {turn_sun(work / 'zones/oldtown/lighting/dawn.toml', 40.0)}"
    turned = [
        turn_sun(work / f"zones/{z}/lighting/{t}.toml", 40.0)
        for z, t in (("harbour", "dawn"), ("harbour", "noon"), ("oldtown", "dawn"))
    ]
    return "suns turned: " + "; ".join(turned)


def story(root: Path, lfs: bool, rounds: int, samples: int, cache: Path, worker: str | None, log) -> list[dict]:
    remote, work = root / "remote.git", root / "work"
    git(root, "init", "-q", "--bare", "-b", "main", str(remote))
    git(root, "clone", "-q", str(remote), str(work))
    if lfs:
        git(work, "lfs", "install", "--local")
    create_examples(work)
    (work / ".gitattributes").write_text(LFS_ATTRIBUTES if lfs else PLAIN_ATTRIBUTES)
    git(work, "add", "-A")
    git(work, "commit", "-q", "-m", "Example zones")
    git(work, "push", "-q", "origin", "main")
    config = VcsConfig.for_data_dir(
        root / "farm",
        "file://" + str(remote),
        quality="preview",
        samples=samples,
        author_name=FARM_NAME,
        author_email=FARM_EMAIL,
        group_wait_s=3600.0,
    )
    backend = LocalBackend(cache, worker=worker)
    watcher = Watcher(config, backend)
    rows = []
    try:
        for round_no in range(rounds + 1):
            if round_no:
                git(work, "pull", "-q", "--no-rebase", "origin", "main")
                what = edit(work, round_no)
                git(work, "commit", "-q", "-am", f"round {round_no}: {what}")
                git(work, "push", "-q", "origin", "main")
            t0 = time.monotonic()
            baked_before = len(backend.submitted)
            watcher.run_until_idle(timeout=3600)
            row = {
                "round": round_no,
                "baked": len(backend.submitted) - baked_before,
                "seconds": time.monotonic() - t0,
                **measure(remote),
            }
            rows.append(row)
            log(
                f"   {'lfs' if lfs else 'plain'} round {round_no}: {row['commits']} commits, git {mib(row['git'])}, "
                f"LFS store {mib(row['lfs_store'])}, clone {mib(row['clone'])} ({row['baked']} bakes, "
                f"{row['seconds']:.0f} s, load {os.getloadavg()[0]:.1f})"
            )
    finally:
        watcher.stop()
        backend.close()
    return rows


def mib(n: int) -> str:
    return f"{n / (1 << 20):.2f} MiB"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.lfs_growth", description=__doc__.split("\n\n")[0])
    ap.add_argument("--dir", type=Path, default=Path("out/lfs-growth"))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--samples", type=int, default=4)
    args = ap.parse_args(argv)
    root = args.dir.absolute()
    for story_dir in ("plain", "lfs"):
        shutil.rmtree(root / story_dir, ignore_errors=True)
        (root / story_dir).mkdir(parents=True)
    cache = root / "bake-cache"  # shared (and kept between runs): the LFS run bakes nothing the plain run baked
    worker = os.environ.get("BAKEFARM_WORKER")
    t0 = time.monotonic()
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    plain = story(root / "plain", False, args.rounds, args.samples, cache, worker, lambda s: print(s, flush=True))
    lfs = story(root / "lfs", True, args.rounds, args.samples, cache, worker, lambda s: print(s, flush=True))
    print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; {time.monotonic() - t0:.0f} s\n")
    print("| round | commits | plain: git = clone (MiB) | LFS: git (MiB) | LFS: store (MiB) | LFS: clone (MiB) |")
    print("|---:|---:|---:|---:|---:|---:|")
    for p, q in zip(plain, lfs, strict=True):
        print(
            f"| {p['round']} | {p['commits']} | {p['git'] / (1 << 20):.2f} | {q['git'] / (1 << 20):.2f} | "
            f"{q['lfs_store'] / (1 << 20):.2f} | {q['clone'] / (1 << 20):.2f} |"
        )
    last_p, last_q, first_p = plain[-1], lfs[-1], plain[0]
    growth = (last_p["git"] - first_p["git"]) / max(1, args.rounds)
    print(
        f"\nplain: +{growth / (1 << 20):.2f} MiB of git history per round; with LFS: "
        f"+{(last_q['git'] - lfs[0]['git']) / max(1, args.rounds) / 1024:.1f} KiB of git per round, "
        f"+{(last_q['lfs_store'] - lfs[0]['lfs_store']) / max(1, args.rounds) / (1 << 20):.2f} MiB of LFS store"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
