"""``bakefarm serve``: the scheduler (web API + queue), and ``bakefarm artist``: the named
artist tokens, run on the scheduler host against its database -- commands of the service package.

The core's CLI (:mod:`bakefarm.cli`) finds this module through the ``bakefarm.commands`` entry
point of services/pyproject.toml, so the core package never imports the service.

    bakefarm serve [--host H] [--port P] [--data DIR] [--db URL] [--store DIR|s3://...]
                   [--worker-token T] [--submit-token T] [--lease-seconds S] ...
    bakefarm artist add NAME | list [--json] | revoke NAME   [--data DIR] [--db URL]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["register", "cmd_serve", "cmd_artist", "check_database", "check_store"]


def register(sub) -> None:
    s = sub.add_parser("serve", help="run the scheduler (web API + queue)")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8600, help="0 picks a free port (see --ready-file)")
    s.add_argument("--data", metavar="DIR", type=Path, help="state folder (default ./farm or $BAKEFARM_DATA_DIR)")
    s.add_argument("--db", metavar="URL",
                   help="database: SQLite file or URL, postgresql://... (default DATA/bakefarm.db)")
    s.add_argument("--store", metavar="DIR|URL", help="blob store: folder or s3://bucket/prefix (default DATA/blobs)")
    s.add_argument("--results", metavar="DIR", type=Path, help="assembled bakes (default DATA/results)")
    s.add_argument("--worker-token", metavar="T", help="workers' registration secret ($BAKEFARM_WORKER_TOKEN)")
    s.add_argument("--submit-token", metavar="T", help="submitters' secret ($BAKEFARM_SUBMIT_TOKEN)")
    s.add_argument("--lease-seconds", type=float)
    s.add_argument("--heartbeat-interval", type=float)
    s.add_argument("--max-attempts", type=int)
    s.add_argument("--blocklist-after", type=int)
    s.add_argument("--log-level")
    s.add_argument("--ready-file", type=Path, help="write the server's URL here once it listens")
    s.set_defaults(run=cmd_serve)

    # the database options of serve, for the admin commands that open the scheduler's database
    db = argparse.ArgumentParser(add_help=False)
    db.add_argument("--data", metavar="DIR", type=Path,
                    help="the scheduler's state folder (default ./farm or $BAKEFARM_DATA_DIR)")
    db.add_argument("--db", metavar="URL", help="its database, as given to `bakefarm serve` ($BAKEFARM_DB_URL; "
                                                "default DATA/bakefarm.db)")
    a = sub.add_parser("artist", help="named artist tokens (run on the scheduler host)")
    asub = a.add_subparsers(dest="artist_command", metavar="add|list|revoke", required=True)
    add = asub.add_parser("add", parents=[db], help="make an artist's token (printed once; only its hash is kept)")
    add.add_argument("name", metavar="NAME", help="the artist's name (a-z 0-9 . _ -, at most 64)")
    ls = asub.add_parser("list", parents=[db], help="the artists and whether their token is revoked")
    ls.add_argument("--json", action="store_true", help="one JSON document, for scripts")
    rv = asub.add_parser("revoke", parents=[db], help="refuse an artist's token from now on (their bakes stay)")
    rv.add_argument("name", metavar="NAME")
    a.set_defaults(run=cmd_artist)


# serve's flags -> Settings fields (the environment spells a field BAKEFARM_<FIELD>)
_SERVE_FLAGS = (("data", "data_dir"), ("db", "db_url"), ("store", "store"), ("results", "results_dir"),
                ("worker_token", "worker_token"), ("submit_token", "submit_token"),
                ("lease_seconds", "lease_seconds"), ("heartbeat_interval", "heartbeat_interval_s"),
                ("max_attempts", "max_attempts"), ("blocklist_after", "blocklist_after"),
                ("log_level", "log_level"))


def _setting_source(field: str) -> str:
    """``worker_token (--worker-token / BAKEFARM_WORKER_TOKEN)``: where a person sets a setting."""
    flags = {key: flag for flag, key in _SERVE_FLAGS}
    env = f"BAKEFARM_{field.upper()}"
    if field in flags:
        return f"{field} (--{flags[field].replace('_', '-')} / {env})"
    return f"{field} ({env})" if field.isidentifier() else field


_DB_HINT = ("set --db / BAKEFARM_DB_URL to a SQLite file or postgresql://USER@HOST:PORT/DB "
            "(default: DATA/bakefarm.db, DATA from --data / BAKEFARM_DATA_DIR)")


def check_database(url: str, what: str = "serve") -> None:
    """Open the database and bring its schema up to date before listening: a database that is
    down, missing or read-only is one line naming --db, not a failed startup inside uvicorn.
    (The app's startup migrates again; that is a no-op by then.)"""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError, SQLAlchemyError

    from bakefarm.cli_errors import CliError, UsageError, one_line
    from bakefarm.queue.db import make_engine, migrate, normalise_url

    try:
        shown = make_url(normalise_url(url)).render_as_string(hide_password=True)
    except (ArgumentError, ValueError):
        raise UsageError(f"{what}: {url!r} is not a database URL: {_DB_HINT}") from None
    try:
        engine = make_engine(url)
    except (ArgumentError, NoSuchModuleError, ValueError, ImportError) as e:  # ImportError: no such driver
        raise UsageError(f"{what}: bad database URL {shown} ({one_line(str(e))}): {_DB_HINT}") from None
    except OSError as e:
        raise CliError(f"{what}: cannot create the folder of the database {url} "
                       f"({e.filename}: {e.strerror or e}): {_DB_HINT}") from None
    try:
        migrate(engine)
    except (SQLAlchemyError, OSError) as e:
        why = one_line(str(e.orig) if isinstance(e, DBAPIError) else str(e)) or type(e).__name__
        todo = ("check that its folder exists and is writable, or" if engine.url.get_backend_name() == "sqlite"
                else "start the database server, or")
        raise CliError(f"{what}: cannot open the database {shown} ({why}): {todo} {_DB_HINT}") from None
    finally:
        if "engine" in locals():
            engine.dispose()


def check_store(spec: str) -> None:
    """Open the blob store before listening (a folder that cannot be made is one line naming
    --store).  An S3 store is not contacted here: /health reports it."""
    from bakefarm.cli_errors import CliError, UsageError, one_line
    from bakefarm.store import open_store

    hint = ("set --store / BAKEFARM_STORE to a writable folder or s3://bucket/prefix "
            "(default: DATA/blobs, DATA from --data / BAKEFARM_DATA_DIR)")
    try:
        open_store(spec)
    except ValueError as e:
        raise UsageError(f"serve: bad blob store ({one_line(str(e))}): {hint}") from None
    except OSError as e:
        raise CliError(f"serve: cannot open the blob store {e.filename or spec} ({e.strerror or e}): {hint}") from None
    except Exception as e:  # an S3 client's own errors (create=1 makes the bucket here)
        raise CliError(f"serve: cannot open the blob store {spec} ({type(e).__name__}: {one_line(str(e))}): "
                       f"{hint}") from None


def cmd_serve(args) -> int:
    import socket

    import uvicorn
    from pydantic import ValidationError

    from bakefarm.cli_errors import CliError, UsageError

    from .app import create_app
    from .settings import Settings

    kw = {}
    for flag, key in _SERVE_FLAGS:
        v = getattr(args, flag)
        if v is not None:
            kw[key] = v
    try:
        settings = Settings(**kw)
    except ValidationError as e:
        parts = []
        for err in e.errors():
            loc = ".".join(str(x) for x in err.get("loc", ())) or "settings"
            parts.append(f"{_setting_source(loc)}: {str(err.get('msg')).removeprefix('Value error, ')}")
        raise UsageError("serve: bad settings: " + "; ".join(parts)) from None
    check_database(settings.database_url)
    check_store(settings.store_spec)
    sock = socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((args.host, args.port))
    except OSError as e:
        raise CliError(f"serve: cannot listen on {args.host}:{args.port} ({e.strerror or e}): "
                       "choose another --port / --host") from None
    port = sock.getsockname()[1]
    host = f"[{args.host}]" if ":" in args.host else args.host
    url = f"http://{host}:{port}"
    app = create_app(settings)
    from .coalesce import CoalescingHttpToolsProtocol  # an answer's head and body in one send

    config = uvicorn.Config(app, log_level="warning", access_log=False, timeout_graceful_shutdown=3,
                            lifespan="on", http=CoalescingHttpToolsProtocol)
    server = uvicorn.Server(config)

    if args.ready_file is not None:
        import threading

        ready = Path(args.ready_file)

        def _announce():
            while not server.started:
                if server.should_exit:
                    return
                time.sleep(0.02)
            tmp = ready.with_name(ready.name + ".tmp")
            tmp.write_text(url + "\n")
            tmp.replace(ready)

        threading.Thread(target=_announce, daemon=True).start()

    print(f"bakefarm scheduler on {url} (database {settings.database_url.split('@')[-1]}, "
          f"results {settings.results_path})", file=sys.stderr, flush=True)
    server.run(sockets=[sock])
    return 0


def _farm_for_admin(args, what: str):
    """The queue over the scheduler's database (the one `bakefarm serve` with the same --data /
    --db or environment uses), its schema brought up to date as serve does."""
    from pydantic import ValidationError

    from bakefarm.cli_errors import UsageError
    from bakefarm.queue.db import make_engine
    from bakefarm.queue.machine import Farm

    from .settings import DatabaseSettings

    kw = {key: getattr(args, flag) for flag, key in (("data", "data_dir"), ("db", "db_url"))
          if getattr(args, flag) is not None}
    try:
        settings = DatabaseSettings(**kw)
    except ValidationError as e:
        err = e.errors()[0]
        raise UsageError(f"{what}: bad settings: {_setting_source('.'.join(map(str, err['loc'])))}: "
                         f"{err['msg']}") from None
    _existing_sqlite(settings.database_url, what)
    check_database(settings.database_url, what)
    return Farm(make_engine(settings.database_url))


def _existing_sqlite(url: str, what: str) -> None:
    """An admin command never makes a new SQLite database (serve does): a token added to a fresh
    file beside the real one would be refused by the scheduler with no clue why."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    from bakefarm.cli_errors import CliError
    from bakefarm.queue.db import normalise_url

    try:
        u = make_url(normalise_url(url))
    except (ArgumentError, ValueError):
        return  # check_database says what is wrong with it
    if u.get_backend_name() == "sqlite" and u.database and not Path(u.database).is_file():
        raise CliError(f"{what}: no scheduler database at {u.database}: pass the --data / --db (or "
                       f"BAKEFARM_DATA_DIR / BAKEFARM_DB_URL) that `bakefarm serve` runs with")


def _when(ts: float | None) -> str:
    from datetime import UTC, datetime

    return "-" if ts is None else datetime.fromtimestamp(ts, UTC).strftime("%Y-%m-%d %H:%M:%SZ")


def cmd_artist(args) -> int:
    """``bakefarm artist add NAME``: the token on stdout (once), a note on stderr;
    ``list``: name, created, revoked; ``revoke NAME``.  A bad, duplicate or unknown name is one line."""
    import json

    from bakefarm.cli_errors import CliError, UsageError
    from bakefarm.queue.artists import check_artist_name
    from bakefarm.queue.errors import FarmError, Invalid

    what = f"artist {args.artist_command}"
    name = getattr(args, "name", None)
    if name is not None:
        try:
            check_artist_name(name)
        except Invalid as e:
            raise UsageError(f"{what}: {e}") from None
    farm = _farm_for_admin(args, what)
    try:
        if args.artist_command == "add":
            token = farm.add_artist(name)
            print(token, flush=True)
            print(f"artist {name} added: give them this token (they set BAKEFARM_ARTIST_TOKEN or pass --token); "
                  "only its hash is stored, so it is not shown again", file=sys.stderr)
        elif args.artist_command == "revoke":
            farm.revoke_artist(name)
            print(f"artist {name} revoked: the scheduler refuses their token from now on (their bakes stay)")
        else:
            rows = farm.list_artists()
            if args.json:
                print(json.dumps([{"name": r["name"], "created_at": r["created_at"], "revoked_at": r["revoked_at"],
                                   "revoked": r["revoked_at"] is not None} for r in rows], indent=2))
            elif not rows:
                print("no artists: `bakefarm artist add NAME` makes one", file=sys.stderr)
            else:
                width = max(len("name"), *(len(r["name"]) for r in rows))
                print(f"{'name':<{width}}  {'created':<20}  revoked")
                for r in rows:
                    print(f"{r['name']:<{width}}  {_when(r['created_at']):<20}  {_when(r['revoked_at'])}")
    except FarmError as e:
        raise CliError(f"{what}: {e}") from None
    finally:
        farm.engine.dispose()
    return 0
