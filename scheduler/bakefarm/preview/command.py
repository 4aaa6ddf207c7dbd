"""``bakefarm preview``: the artist's command (registered in ``bakefarm.cli.COMMAND_MODULES``).

    bakefarm preview [--zone Z]... [--tod NAME]... [--all-tods] [--products LIST]
                     [--region x0,z0,x1,z1] [--quality preview|final] [--watch]
                     [--repo DIR] [--server URL] [--token T]
    bakefarm preview --discard | --pull | --list   [--repo DIR]

Run inside a clone of the asset repository; docs/preview.md is the workflow.  Errors are raised
(one line from ``cli.main``): an invalid zone file is the ``bakefarm validate`` line (exit 2)
before anything is uploaded, an unreachable farm one line (exit 1), outside a clone one line.
"""

from __future__ import annotations

import re
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

__all__ = ["register", "cmd_preview"]

AFTER = ("previews are in place and kept out of commits: `bakefarm preview --discard` restores the check-in, "
         "`bakefarm preview --pull` pulls the farm's next one")


def register(sub) -> None:
    from ..cli import _products

    p = sub.add_parser("preview", help="bake your uncommitted zone edits on the farm, into your working copy")
    p.add_argument("--zone", action="append", default=[], metavar="Z", help="only this zone (repeatable)")
    p.add_argument("--tod", action="append", default=[], metavar="NAME",
                   help="only these times of day (repeatable; default: the changed ones)")
    p.add_argument("--all-tods", action="store_true", help="every time of day of a changed zone")
    p.add_argument("--products", type=_products, default=("irradiance", "ao", "height"), metavar="LIST",
                   help="comma-separated: irradiance,ao,height (default: all that changed)")
    p.add_argument("--region", metavar="x0,z0,x1,z1",
                   help="bake only what a lookup in this rectangle (metres) touches, onto HEAD's check-in")
    p.add_argument("--quality", choices=("preview", "final"), default="preview",
                   help="the last stage: preview (default), or preview then final")
    p.add_argument("--watch", action="store_true", help="preview again on every save of a zone file")
    p.add_argument("--discard", action="store_true", help="restore every file a preview wrote to HEAD's version")
    p.add_argument("--pull", action="store_true",
                   help="discard the previews, git pull, and say which ones the pulled check-in supersedes")
    p.add_argument("--list", action="store_true", help="the previews in place")
    p.add_argument("--repo", type=Path, metavar="DIR", help="the clone (default: the current folder)")
    p.add_argument("--server", metavar="URL")
    p.add_argument("--token", metavar="T", help="artist token ($BAKEFARM_ARTIST_TOKEN, else $BAKEFARM_SUBMIT_TOKEN)")
    p.set_defaults(run=cmd_preview)
    # `--region -40,-40,24,24`: argparse takes an argument starting with "-" for an option unless
    # it looks like a negative number; a comma list of numbers is one too (argparse has no public
    # switch for this, so its matcher is widened)
    p._negative_number_matcher = re.compile(r"^-\d+$|^-\d*\.\d+$|^-?[\d.]+(,\s*-?[\d.]+)+$")


def _say(line: str) -> None:
    print(line, flush=True)


def _plan(wc, args):
    from .changes import find_changes

    return find_changes(wc, zones=args.zone, tods=args.tod, all_tods=args.all_tods, products=args.products)


def _describe_plan(plan) -> list[str]:
    lines = []
    for z in plan.zones:
        for k in z.selected:
            c = z.changes[k]
            lines.append(f"changed: {k}: {c.why}" if c.changed else f"included: {k}: unchanged (--all-tods)")
    return lines


def _nothing(wc, plan) -> str:
    from .previews import PreviewState

    looked = ", ".join(plan.looked_at) if plan.looked_at else "no zone has an edit"
    line = f"nothing changed: the working copy matches the check-in at HEAD {plan.head[:12]} ({looked})"
    n = len(PreviewState(wc).products)
    if n:
        line += f"; {n} preview{'s are' if n != 1 else ' is'} still in place (`bakefarm preview --discard`)"
    return line


@contextmanager
def _sigterm_as_interrupt():
    """SIGTERM ends a preview as Ctrl-C does, its running bakes cancelled: a preview started in
    the background by a script or a service manager has SIGINT ignored (POSIX), and is stopped
    with SIGTERM.  The handler before is put back (``preview`` may run inside another program)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(_signum, _frame):
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def cmd_preview(args) -> int:
    from ..cli_errors import UsageError
    from .workcopy import WorkCopy

    modes = [m for m in ("discard", "pull", "list", "watch") if getattr(args, m)]
    if len(modes) > 1:
        raise UsageError(f"preview: --{modes[0]} and --{modes[1]} cannot be combined")
    wc = WorkCopy.find(args.repo or Path.cwd())
    if args.discard:
        return _discard(wc)
    if args.pull:
        return _pull(wc, args)
    if args.list:
        return _list(wc)
    from .upload import parse_region

    region = parse_region(args.region) if args.region else None
    plan = _plan(wc, args)  # validates every zone looked at: nothing is uploaded before this
    if args.watch:
        with _sigterm_as_interrupt():
            return _watch(wc, args, region, plan)
    if not plan.selected:
        _say(_nothing(wc, plan))
        return 0
    for line in _describe_plan(plan):
        _say(line)
    from .run import PreviewRun
    from .upload import farm_client, refused_token

    with farm_client(args) as client, refused_token(args):
        run = PreviewRun(wc, client, plan, last=args.quality, region=region)
        try:
            with _sigterm_as_interrupt():
                run.start()
                run.wait()
        except KeyboardInterrupt:
            run.progress.clear()
            gone = run.cancel()
            print(f"interrupted: cancelled {len(gone)} bake{'s' if len(gone) != 1 else ''}", file=sys.stderr)
            raise
    _say(AFTER)
    return 0


def _watch(wc, args, region, first_plan) -> int:
    from .run import PreviewRun
    from .upload import farm_client, refused_token
    from .watch import Watch

    plans = [first_plan]

    def make_plan():
        return plans.pop() if plans else _plan(wc, args)

    with farm_client(args) as client, refused_token(args):
        w = Watch(wc.root / wc.zones_dir, make_plan,
                  lambda plan: PreviewRun(wc, client, plan, last=args.quality, region=region), _say)
        try:
            w.loop()
        except KeyboardInterrupt:
            return 0
    return 0


def _discard(wc) -> int:
    from .previews import discard

    rep = discard(wc)
    if not (rep.restored or rep.removed or rep.kept or rep.products):
        _say("nothing to discard: no preview is in place")
        return 0
    for p in rep.restored:
        _say(f"restored {p} (HEAD's version)")
    for p in rep.removed:
        _say(f"removed {p} (only a preview had it)")
    for p in rep.kept:
        _say(f"kept {p}: changed since a preview wrote it")
    _say(f"discarded {len(rep.products)} preview{'s' if len(rep.products) != 1 else ''}: the working copy holds "
         "the check-in again (your zone edits are untouched)")
    return 0


def _pull(wc, args) -> int:
    from ..zones import AssetError
    from .pull import pull

    rep = pull(wc)
    for line in rep.git_output.splitlines():
        _say(f"git: {line}")
    if rep.discarded:
        _say(f"discarded {len(rep.discarded)} preview{'s' if len(rep.discarded) != 1 else ''} before pulling: "
             + ", ".join(rep.discarded))
    for line in rep.superseded:
        _say(line)
    if rep.before == rep.after:
        _say("already up to date: no new check-in")
    try:
        plan = _plan(wc, args)
    except AssetError as e:
        _say(f"your working copy does not validate: {e}")
        return 0
    if plan.selected:
        _say("your edits still differ from the check-in: " + ", ".join(str(k) for _, k in plan.selected)
             + " (`bakefarm preview` bakes them on top of it)")
    else:
        _say(f"your working copy matches the check-in at {plan.head[:12]}")
    return 0


def _list(wc) -> int:
    from .previews import PreviewState

    st = PreviewState(wc)
    if not st.products:
        _say("no preview is in place")
        return 0
    for key, info in sorted(st.products.items()):
        region = f", region {','.join(f'{v:g}' for v in info['region'])}" if info.get("region") else ""
        _say(f"{key}: {info['quality']} quality, bake {info['bake_id'][:8]}, on {info['base_commit'][:12]}{region}")
    _say(f"{len(st.files)} files written (`bakefarm preview --discard` restores them)")
    return 0
