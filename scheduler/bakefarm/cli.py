"""The ``bakefarm`` command line.

    bakefarm bake ZONE_DIR --tod NAME --out DIR [--quality preview|final]
                  [--products irradiance,ao,height] [--samples N] [--threads N] [--worker PATH]
    bakefarm validate ZONE_DIR
    bakefarm examples create DIR [--delft-source PATH]

Further command groups live in their own modules (one line each in COMMAND_MODULES): a module
defines ``register(subparsers)``, which adds its parsers and sets ``run=<function(args) -> int>``
with ``set_defaults``.

Bad input (asset errors, bad usage) exits with code 2 and one line on stderr,
``bakefarm: error: <message>``; other failures exit with 1, the same way.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from . import __version__

PROG = "bakefarm"

# Modules that add command groups; each has register(subparsers). Order sets --help order.
COMMAND_MODULES: tuple[str, ...] = ("bakefarm.texcmd", "bakefarm.farm_cli", "bakefarm.vcs.cli")


class UsageError(Exception):
    """Bad usage or bad input: exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # never print usage + traceback-ish noise; main() reports
        raise UsageError(message)


def _products(text: str) -> tuple[str, ...]:
    from .plan import parse_products

    try:
        return parse_products(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} must be at least 1")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Height-slice indirect lighting bakes for game zones.")
    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    b = sub.add_parser("bake", help="bake a zone locally with bakefarm-worker")
    b.add_argument("zone_dir", metavar="ZONE_DIR", type=Path)
    b.add_argument("--tod", metavar="NAME", help="time of day (lighting/NAME.toml); needed for irradiance")
    b.add_argument("--out", metavar="DIR", type=Path, required=True, help="output folder")
    b.add_argument("--quality", choices=("preview", "final"), default="preview")
    b.add_argument("--products", type=_products, default=("irradiance", "ao", "height"),
                   metavar="LIST", help="comma-separated: irradiance,ao,height (default: all)")
    b.add_argument("--samples", type=_positive_int, metavar="N", help="override the quality's samples per texel")
    b.add_argument("--threads", type=_positive_int, metavar="N", help="worker threads (default: all cores)")
    b.add_argument("--worker", metavar="PATH", help="bakefarm-worker binary")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")

    v = sub.add_parser("validate", help="validate a zone and all its lighting files")
    v.add_argument("zone_dir", metavar="ZONE_DIR", type=Path)

    e = sub.add_parser("examples", help="example zones")
    esub = e.add_subparsers(dest="examples_command", metavar="ACTION", parser_class=_Parser)
    ec = esub.add_parser("create", help="write the example zones into DIR")
    ec.add_argument("dir", metavar="DIR", type=Path)
    ec.add_argument("--delft-source", metavar="PATH", default=None,
                    help="source data for the Delft example (optional)")

    import importlib

    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return p


def _cmd_validate(args) -> int:
    from .zones import list_times_of_day, load_lighting, load_zone

    zone = load_zone(args.zone_dir)
    tods = list_times_of_day(zone)
    for tod in tods:
        load_lighting(zone, tod)
    n = len(zone.geometry)
    print(f"OK {zone.name}: {zone.resolution}x{zone.resolution}, {zone.num_levels} levels, "
          f"{n} geometry file{'s' if n != 1 else ''}, "
          f"times of day: {', '.join(tods) if tods else '(none)'}")
    return 0


def _cmd_bake(args) -> int:
    from .bake import bake

    if "irradiance" in args.products and not args.tod:
        raise UsageError("bake: --tod NAME is required for the irradiance product")
    res = bake(args.zone_dir, args.tod, args.out, quality=args.quality, products=args.products,
               samples=args.samples, threads=args.threads, worker=args.worker,
               progress=not args.no_progress and sys.stderr.isatty())
    print(f"baked {len(res.jobs)} jobs -> {len(res.slices)} slices in {res.out_dir / 'slices'}")
    print(f"manifest: {res.manifest}")
    return 0


def _cmd_examples(args) -> int:
    if args.examples_command != "create":
        raise UsageError("examples: expected an action (create)")
    try:
        from .examples import create_examples
    except ImportError as e:
        raise RuntimeError(f"examples are not available: {e}") from None
    delft = Path(args.delft_source) if args.delft_source else None
    made = create_examples(Path(args.dir), delft_source=delft)
    if isinstance(made, (list, tuple)):
        for m in made:
            print(m)
    else:
        print(f"examples written to {args.dir}")
    return 0


def _fail(message: str, code: int) -> int:
    line = " | ".join(part.strip() for part in str(message).splitlines() if part.strip())
    print(f"{PROG}: error: {line}", file=sys.stderr)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    from .bake import BakeError, WorkerError
    from .slices import SliceError
    from .zones import AssetError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            raise UsageError("expected a command: bake, validate or examples (see --help)")
        if args.command == "validate":
            return _cmd_validate(args)
        if args.command == "bake":
            return _cmd_bake(args)
        if args.command == "examples":
            return _cmd_examples(args)
        if getattr(args, "run", None) is not None:
            return args.run(args)
        raise UsageError(f"unknown command {args.command!r}")
    except SystemExit as e:  # --help / --version
        return e.code if isinstance(e.code, int) else 0
    except (UsageError, AssetError) as e:
        return _fail(str(e), 2)
    except WorkerError as e:
        return _fail(str(e), 2 if e.bad_input else 1)
    except (BakeError, SliceError, RuntimeError) as e:
        return _fail(str(e), 1)
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        return _fail(f"{where}{e.strerror or e}", 1)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)


def entry() -> None:  # pragma: no cover
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    # `python -m bakefarm.cli`: run the imported module, so that the exceptions command modules
    # raise (bakefarm.cli.UsageError) are the ones main() catches
    from bakefarm.cli import main as _main

    sys.exit(_main())
