"""The ``bakefarm`` command line.

    bakefarm bake ZONE_DIR --tod NAME[,NAME...] --out DIR [--quality preview|final]
                  [--products irradiance,ao,height] [--samples N] [--threads N] [--worker PATH]
    bakefarm validate ZONE_DIR
    bakefarm examples create DIR [--delft-source PATH]   (from bakefarm_tools, when installed)

Further command groups live in their own modules: the core's are listed in COMMAND_MODULES,
other packages add theirs as ``bakefarm.commands`` entry points (``name = "package.module"`` in
their pyproject.toml).  A module defines ``register(subparsers)``, which adds its parsers and sets
``run=<function(args) -> int>`` with ``set_defaults``.

Every failure is one line on stderr, ``bakefarm: error: <message>``, and an exit code: 2 for bad
usage or bad local input (nothing was contacted), 1 for a failure at run time (the scheduler,
database, repository or worker failed or refused), 130 when interrupted.  The mapping from
exceptions to that line is in one place, :func:`main` (with :mod:`bakefarm.cli_errors`); commands
raise, they do not print their own errors.  ``BAKEFARM_DEBUG=1`` shows the traceback as well.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .cli_errors import CliError, UsageError, describe, one_line

PROG = "bakefarm"

# Modules that add command groups; each has register(subparsers). Order sets --help order.
COMMAND_MODULES: tuple[str, ...] = ("bakefarm.texcmd", "bakefarm.farm_cli", "bakefarm.vcs.cli",
                                     "bakefarm.preview.command")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # never print usage + traceback-ish noise; main() reports
        raise UsageError(message)


class _CommandListFormatter(argparse.HelpFormatter):
    """One line a command: room for the longest command name (export-ktx2) before its help."""

    def __init__(self, prog: str):
        super().__init__(prog, max_help_position=30, width=100)
        self._action_max_length = 18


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
    p = _Parser(prog=PROG, description="Height-slice indirect lighting bakes for game zones.",
                epilog="`bakefarm COMMAND --help` shows a command's options.  Exit codes: 0 done, 1 failed at "
                       "run time, 2 bad usage or input (docs/farm.md, Errors and exit codes).",
                formatter_class=_CommandListFormatter)
    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", title="commands", parser_class=_Parser)

    b = sub.add_parser("bake", help="bake a zone locally with bakefarm-worker")
    b.add_argument("zone_dir", metavar="ZONE_DIR", type=Path)
    b.add_argument("--tod", metavar="NAME", help="time of day (lighting/NAME.toml); needed for irradiance; "
                   "several (noon,dawn,night): one pass, into DIR/<tod>/ each")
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

    for module in command_modules():
        module.register(sub)
    return p


def command_modules() -> list:
    """The core's command modules, then those other installed packages register under the
    ``bakefarm.commands`` entry-point group (the service's ``serve``, the tools' ``examples``):
    the core names no package that depends on it."""
    import importlib
    from importlib.metadata import entry_points

    modules = [importlib.import_module(name) for name in COMMAND_MODULES]
    for ep in sorted(entry_points(group="bakefarm.commands"), key=lambda ep: ep.name):
        module = ep.load()
        if module not in modules:
            modules.append(module)
    return modules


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
    progress = not args.no_progress and sys.stderr.isatty()
    tods = [t.strip() for t in (args.tod or "").split(",") if t.strip()]
    if len(tods) > 1:  # several times of day, one worker run: DIR/<tod>/ each (bakefarm.bake.bake_times)
        from .bake import bake_times

        for tod, res in bake_times(args.zone_dir, tods, args.out, quality=args.quality, products=args.products,
                                   samples=args.samples, threads=args.threads, worker=args.worker,
                                   progress=progress).items():
            print(f"{tod}: {len(res.jobs)} jobs -> {len(res.slices)} slices in {res.out_dir / 'slices'}")
        return 0
    res = bake(args.zone_dir, args.tod, args.out, quality=args.quality, products=args.products,
               samples=args.samples, threads=args.threads, worker=args.worker, progress=progress)
    print(f"baked {len(res.jobs)} jobs -> {len(res.slices)} slices in {res.out_dir / 'slices'}")
    print(f"manifest: {res.manifest}")
    return 0


def _fail(message: str, code: int) -> int:
    print(f"{PROG}: error: {one_line(message)}", file=sys.stderr)
    return code


class _NotLoaded(Exception):
    """Stands for an error class whose module was never imported (so nothing raised it)."""


def _loaded(module: str, name: str) -> type:
    """An error class if its module was imported: the error path imports nothing heavy (numpy)."""
    return getattr(sys.modules.get(module), name, _NotLoaded)


def _known(e: BaseException) -> tuple[str, int] | None:
    """(message, exit code) for an exception a command let through; None: a bug."""
    mapped = describe(e)
    if mapped is not None:
        return str(mapped), mapped.exit_code
    if isinstance(e, _loaded("bakefarm.zones", "AssetError")):
        return str(e), 2
    if isinstance(e, _loaded("bakefarm.bake", "WorkerError")):
        return str(e), 2 if e.bad_input else 1  # type: ignore[attr-defined]
    if isinstance(e, (_loaded("bakefarm.bake", "BakeError"), _loaded("bakefarm.slices", "SliceError"), RuntimeError)):
        return str(e), 1
    if isinstance(e, OSError):
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        return f"{where}{e.strerror or e}", 1
    return None


def _run(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    args = parser.parse_args(argv)
    if args.command is None:  # bare `bakefarm`: the commands, on stderr, as a usage error
        parser.print_help(sys.stderr)
        return 2
    if args.command == "validate":
        return _cmd_validate(args)
    if args.command == "bake":
        return _cmd_bake(args)
    if getattr(args, "run", None) is not None:
        return args.run(args)
    raise UsageError(f"unknown command {args.command!r}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        return _run(parser, argv)
    except SystemExit as e:  # --help / --version
        return e.code if isinstance(e.code, int) else 0
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except CliError as e:
        return _fail(str(e), e.exit_code)
    except Exception as e:  # the one place errors become a line for people
        if os.environ.get("BAKEFARM_DEBUG"):
            raise
        known = _known(e)
        if known is not None:
            return _fail(*known)
        return _fail(f"unexpected {type(e).__name__}: {e} (a bug: run again with BAKEFARM_DEBUG=1 and report "
                     "the traceback)", 1)


def entry() -> None:  # pragma: no cover
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    # `python -m bakefarm.cli`: run the imported module, so that the exceptions command modules
    # raise (bakefarm.cli.UsageError) are the ones main() catches
    from bakefarm.cli import main as _main

    sys.exit(_main())
