"""``bakefarm watch``: commit-triggered rebakes of an asset repository (registered in cli.COMMAND_MODULES).

    bakefarm watch REPO [--branch main] [--poll S] [--quality final] [--samples N]
                        [--author-name N] [--author-email E] [--data DIR]
                        [--local [--worker PATH] [--threads N]] [--once]
                        [--serve "SERVE OPTIONS"]

Without ``--local`` it runs the scheduler (``bakefarm serve`` with the ``--serve`` options) with
the watcher inside, baking through the farm's queue and workers, and answering push webhooks at
``/api/v1/vcs/webhook``.  With ``--local`` it needs no farm: each product is baked by
``bakefarm-worker`` on this machine.  ``--once`` (local only) processes what is new, waits for
its bakes and check-ins, and exits.  Webhook secrets come from the environment
(``BAKEFARM_VCS_GITHUB_SECRET``, ``BAKEFARM_VCS_GITEA_SECRET``, ``BAKEFARM_VCS_GITLAB_TOKEN``).

Before anything starts, REPO is opened (and fetched, for a URL): a path that is not a git
repository or a remote that cannot be fetched is one line (exit 1), not a failed startup.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

__all__ = ["register"]

_FLAGS = (("branch", "BRANCH"), ("poll", "POLL_INTERVAL_S"), ("quality", "QUALITY"), ("samples", "SAMPLES"),
          ("author_name", "AUTHOR_NAME"), ("author_email", "AUTHOR_EMAIL"), ("baked_dir", "BAKED_DIR"),
          ("zones_dir", "ZONES_DIR"))


def register(sub) -> None:
    from ..cli import _positive_int

    w = sub.add_parser("watch", help="watch an asset repository: bake what each commit changes, check it in")
    w.add_argument("repo", metavar="REPO", help="a URL (fetched into a mirror) or a local repository path")
    w.add_argument("--branch", help="branch to watch (default main)")
    w.add_argument("--poll", type=float, metavar="S", help="poll interval in seconds (default 30)")
    w.add_argument("--quality", choices=("preview", "final"), help="quality of commit bakes (default final)")
    w.add_argument("--samples", type=_positive_int, metavar="N", help="override the quality's samples")
    w.add_argument("--author-name", help="the farm's commit identity (default bakefarm)")
    w.add_argument("--author-email", help="(default bakefarm@localhost)")
    w.add_argument("--baked-dir", help="where baked files go (default baked)")
    w.add_argument("--zones-dir", help="where zones are (default zones)")
    w.add_argument("--data", type=Path, metavar="DIR", help="state folder (default ./farm or $BAKEFARM_DATA_DIR)")
    w.add_argument("--local", action="store_true", help="bake on this machine, no farm")
    w.add_argument("--worker", metavar="PATH", help="bakefarm-worker binary (--local)")
    w.add_argument("--threads", type=_positive_int, metavar="N", help="baker threads (--local)")
    w.add_argument("--once", action="store_true", help="process what is new, wait for it, exit (--local)")
    w.add_argument("--serve", default="", metavar="OPTIONS",
                   help='options of bakefarm serve, quoted: --serve "--port 8600 --worker-token T"')
    w.set_defaults(run=cmd_watch)


def _env(args) -> dict[str, str]:
    env = {"BAKEFARM_VCS_REPO": args.repo}
    for flag, name in _FLAGS:
        v = getattr(args, flag)
        if v is not None:
            env[f"BAKEFARM_VCS_{name}"] = str(v)
    return env


def cmd_watch(args) -> int:
    from ..cli_errors import UsageError
    from .config import ConfigError, VcsConfig

    data = args.data or Path(os.environ.get("BAKEFARM_DATA_DIR", "farm"))
    env = {**os.environ, **_env(args)}
    try:
        config = VcsConfig.from_env(data, env)
    except ConfigError as e:
        raise UsageError(f"watch: {e}") from None
    if args.once and not args.local:
        raise UsageError("watch: --once needs --local (the farm's watcher runs as long as the scheduler)")
    repo = _open_repo(config)
    if args.local:
        return _watch_local(args, config, repo)
    from ..cli import build_parser

    os.environ.update(_env(args))
    import shlex

    extra = shlex.split(args.serve or "")
    serve = build_parser().parse_args(["serve", "--data", str(data), *extra])
    return serve.run(serve)


def _open_repo(config):
    """The watched repository, opened and fetched once, or a CliError saying what to fix."""
    from ..cli_errors import CliError
    from .repo import AssetRepo, RepoError

    try:
        repo = AssetRepo(config)
        repo.fetch()
    except RepoError as e:
        raise CliError(f"watch: {e}: give REPO as a git repository (bare, or without --branch checked out) "
                       "or a URL that `git fetch` can reach, and the branch with --branch") from None
    return repo


def _watch_local(args, config, repo) -> int:
    import logging

    from .backend import LocalBackend
    from .watcher import Watcher

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s", stream=sys.stderr)
    backend = LocalBackend(Path(config.work_dir).parent / "results", worker=args.worker, threads=args.threads)
    watcher = Watcher(config, backend, repo=repo)
    try:
        if args.once:
            watcher.run_until_idle(timeout=24 * 3600)
            for rec in watcher.snapshot()["checkins"][-5:]:
                if rec.get("commit"):
                    print(f"{rec['commit']} {', '.join(rec['products']) or 'removals'}")
            return 0
        watcher.start()
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        return 130
    finally:
        watcher.stop()
        backend.close()
