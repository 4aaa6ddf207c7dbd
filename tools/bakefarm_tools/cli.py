"""``bakefarm examples create DIR [--delft-source PATH]``: registered with the core CLI through
the ``bakefarm.commands`` entry-point group (tools/pyproject.toml), so the core names no tool."""

from __future__ import annotations

from pathlib import Path

from bakefarm.cli_errors import UsageError


def register(sub) -> None:
    e = sub.add_parser("examples", help="write the example zones (examples create DIR)")
    esub = e.add_subparsers(dest="examples_command", metavar="ACTION", parser_class=type(e))
    ec = esub.add_parser("create", help="write the example zones into DIR")
    ec.add_argument("dir", metavar="DIR", type=Path)
    ec.add_argument("--delft-source", metavar="PATH", default=None,
                    help="source data for the Delft example (optional)")
    e.set_defaults(run=_cmd_examples)


def _cmd_examples(args) -> int:
    if args.examples_command != "create":
        raise UsageError("examples: expected an action (create)")
    from .examples import create_examples

    delft = Path(args.delft_source) if args.delft_source else None
    for made in create_examples(Path(args.dir), delft_source=delft):
        print(made)
    return 0
