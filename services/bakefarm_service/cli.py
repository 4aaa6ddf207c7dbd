"""``bakefarm serve``: the scheduler (web API + queue), a command of the service package.

The core's CLI (:mod:`bakefarm.cli`) finds this module through the ``bakefarm.commands`` entry
point of services/pyproject.toml, so the core package never imports the service.

    bakefarm serve [--host H] [--port P] [--data DIR] [--db URL] [--store DIR|s3://...]
                   [--worker-token T] [--submit-token T] [--lease-seconds S] ...
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

__all__ = ["register", "cmd_serve", "check_database", "check_store"]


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


def check_database(url: str) -> None:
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
        raise UsageError(f"serve: {url!r} is not a database URL: {_DB_HINT}") from None
    try:
        engine = make_engine(url)
    except (ArgumentError, NoSuchModuleError, ValueError, ImportError) as e:  # ImportError: no such driver
        raise UsageError(f"serve: bad database URL {shown} ({one_line(str(e))}): {_DB_HINT}") from None
    except OSError as e:
        raise CliError(f"serve: cannot create the folder of the database {url} "
                       f"({e.filename}: {e.strerror or e}): {_DB_HINT}") from None
    try:
        migrate(engine)
    except (SQLAlchemyError, OSError) as e:
        why = one_line(str(e.orig) if isinstance(e, DBAPIError) else str(e)) or type(e).__name__
        todo = ("check that its folder exists and is writable, or" if engine.url.get_backend_name() == "sqlite"
                else "start the database server, or")
        raise CliError(f"serve: cannot open the database {shown} ({why}): {todo} {_DB_HINT}") from None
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
    config = uvicorn.Config(app, log_level="warning", access_log=False, timeout_graceful_shutdown=3,
                            lifespan="on")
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
