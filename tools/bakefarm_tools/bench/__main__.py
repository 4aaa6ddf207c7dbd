"""Run benchmarks: python -m bakefarm_tools.bench [--out FILE] [NAME ...]."""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
from pathlib import Path

from . import BENCHMARKS


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench", description=__doc__)
    parser.add_argument("names", nargs="*", help="benchmark names (default: all)")
    parser.add_argument("--out", type=Path, help="also write the Markdown reports here")
    args = parser.parse_args(argv)
    # long benchmarks run only when named (python -m bakefarm_tools.bench chaos)
    on_request = ("bakefarm_tools.bench.chaos", "bakefarm_tools.bench.error_calibration", "bakefarm_tools.bench.fleet")
    on_request = on_request if args.names else ()
    modules = [importlib.import_module(m) for m in BENCHMARKS + on_request]
    chosen = [m for m in modules if not args.names or m.NAME in args.names]
    if not chosen:
        print(f"no benchmark named {args.names}; have {[m.NAME for m in modules]}", file=sys.stderr)
        return 2
    reports = []
    for module in chosen:
        with tempfile.TemporaryDirectory(prefix=f"bakefarm-bench-{module.NAME}-") as work:
            print(f"== {module.NAME}", flush=True)
            report = module.run(Path(work))
            print(report, flush=True)
            reports.append(report)
    if args.out:
        args.out.write_text("\n\n".join(reports) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
