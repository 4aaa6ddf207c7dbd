"""Run the fuzz harnesses one after another (docs/fuzzing.md).

    .venv/bin/python fuzz/run.py --smoke            # make fuzz-smoke: a bounded run in make test
    .venv/bin/python fuzz/run.py --seconds 600      # make fuzz: the long run, grows build/fuzz/work
    .venv/bin/python fuzz/run.py --seconds 60 webhook gltf_cpp

--smoke starts every harness from the committed seeds only (a fresh scratch corpus), with a fixed
seed and a fixed number of executions, so it is the same run each time and bounded in work, not in
wall-clock time. The long run keeps what it finds in build/fuzz/work/<harness> and continues from
it next time. A crash, an unexpected exception, a timeout (hang), running out of memory or a
missing harness binary fails the run; the input is written to build/fuzz/artifacts/<harness>/.
One harness at a time: the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FUZZ = Path(__file__).resolve().parent
ROOT = FUZZ.parent
BUILD = ROOT / "build" / "fuzz"

# harness name -> (command prefix, dictionary); each has its seeds in fuzz/corpus/<name>
HARNESSES = {
    "zone_toml": ([sys.executable, str(FUZZ / "fuzz_zone_toml.py")], "toml.dict"),
    "lighting_toml": ([sys.executable, str(FUZZ / "fuzz_lighting_toml.py")], "toml.dict"),
    "gltf_python": ([sys.executable, str(FUZZ / "fuzz_gltf_python.py")], "gltf.dict"),
    "webhook": ([sys.executable, str(FUZZ / "fuzz_webhook.py")], "webhook.dict"),
    "verify_exr": ([sys.executable, str(FUZZ / "fuzz_verify_exr.py")], None),
    "gltf_cpp": ([str(BUILD / "gltf_fuzzer")], "gltf.dict"),
}
# --smoke executions per harness (seeds included), about 60 s in all on the shared 2-core machine:
# the glTF one runs levels = "auto" per input (~5/s), the EXR one decodes pixels (~8/s).
SMOKE_RUNS = {"zone_toml": 500, "lighting_toml": 500, "gltf_python": 60, "webhook": 2000,
              "verify_exr": 100, "gltf_cpp": 1500}


def run_one(name: str, *, runs: int | None, seconds: int | None, work: Path, timeout: int) -> tuple[bool, str]:
    cmd, dictionary = HARNESSES[name]
    if not Path(cmd[-1]).exists():
        return False, f"{cmd[-1]} is missing (build it: make fuzz-build)"
    artifacts = BUILD / "artifacts" / name
    artifacts.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    run_flag = "-atheris_runs" if cmd[0] == sys.executable else "-runs"
    args = [*cmd, str(work), str(FUZZ / "corpus" / name),
            f"-timeout={timeout}", "-rss_limit_mb=2048", "-max_len=8192",
            f"-artifact_prefix={artifacts}/", "-print_final_stats=1"]
    if dictionary:
        args.append(f"-dict={FUZZ / 'dict' / dictionary}")
    if runs is not None:
        # atheris counts the seed corpus in its runs; libFuzzer counts only mutations after it
        args += [f"{run_flag}={runs}", "-seed=1"]
    if seconds is not None:
        args.append(f"-max_total_time={seconds}")
    scratch = tempfile.mkdtemp(prefix=f"bakefarm-fuzz-{name}-",
                               dir="/dev/shm" if os.access("/dev/shm", os.W_OK) else None)
    t0 = time.monotonic()
    try:
        proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, errors="replace",
                              env={**os.environ, "BAKEFARM_FUZZ_TMP": scratch})
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    took = time.monotonic() - t0
    out = proc.stdout + proc.stderr
    m = re.search(r"stat::number_of_executed_units:\s*(\d+)", out) or re.search(r"Done (\d+) (?:runs )?in", out)
    execs = m.group(1) if m else "?"
    summary = f"{name}: {execs} executions in {took:.1f} s, exit {proc.returncode}"
    if proc.returncode != 0:
        tail = "\n".join(out.strip().splitlines()[-40:])
        return False, f"{summary}\n{tail}"
    return True, summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("harnesses", nargs="*", help=f"any of {', '.join(HARNESSES)} (default: all)")
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--smoke", action="store_true", help="fixed executions from the committed seeds")
    mode.add_argument("--seconds", type=int, help="fuzz each harness this long, keeping its finds")
    args = ap.parse_args(argv)
    names = args.harnesses or list(HARNESSES)
    unknown = [n for n in names if n not in HARNESSES]
    if unknown:
        ap.error(f"unknown harness {', '.join(unknown)}")
    failed = []
    for name in names:
        if args.smoke:
            scratch = Path(tempfile.mkdtemp(prefix=f"fuzz-smoke-{name}-"))
            try:
                ok, report = run_one(name, runs=SMOKE_RUNS[name], seconds=None, work=scratch, timeout=120)
            finally:
                shutil.rmtree(scratch, ignore_errors=True)
        else:
            ok, report = run_one(name, runs=None, seconds=args.seconds, work=BUILD / "work" / name, timeout=60)
        print(report, flush=True)
        if not ok:
            failed.append(name)
    if failed:
        print(f"fuzz: FAILED {', '.join(failed)} (inputs in {BUILD / 'artifacts'})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
