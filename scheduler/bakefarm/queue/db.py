"""Engines and migrations: SQLite (WAL, one file) by default, PostgreSQL for a real farm."""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import create_engine, event
from sqlalchemy.engine import Engine, make_url

__all__ = ["make_engine", "migrate", "normalise_url", "MIGRATIONS"]

MIGRATIONS = Path(__file__).resolve().parent / "migrations"


def normalise_url(url: str | Path) -> str:
    """``sqlite:///file``, ``postgresql://...`` (-> psycopg 3), or a plain path (-> SQLite file)."""
    text = str(url)
    if "://" not in text:
        return f"sqlite:///{Path(text).absolute()}"
    if text.startswith("postgresql://") or text.startswith("postgres://"):
        return "postgresql+psycopg://" + text.split("://", 1)[1]
    return text


def make_engine(url: str | Path, *, pool_size: int = 8) -> Engine:
    url = normalise_url(url)
    u = make_url(url)
    if u.get_backend_name() == "sqlite":
        db = u.database
        if not db or db == ":memory:":
            raise ValueError("the farm needs an SQLite file, not an in-memory database")
        Path(db).absolute().parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30},
                               pool_size=pool_size, max_overflow=4)

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, _record):  # pragma: no cover - trivial
            # Let SQLAlchemy's BEGIN be the only transaction control: pysqlite's own
            # implicit transactions get in the way of BEGIN IMMEDIATE.
            dbapi_conn.isolation_level = None
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.close()

        @event.listens_for(engine, "begin")
        def _begin(conn):  # pragma: no cover - trivial
            # writers take the lock up front: no deadlock-prone read->write upgrades (straight on
            # the DBAPI connection: SQLAlchemy's statement machinery cost more than the BEGIN)
            conn.connection.dbapi_connection.execute("BEGIN IMMEDIATE")

        return engine
    # each thread of the scheduler keeps two connections (queue/base.py): room for them and the
    # short-lived checkouts of reads beside them
    return create_engine(url, pool_size=pool_size, max_overflow=4 * pool_size, pool_pre_ping=True)


def migrate(engine: Engine) -> str:
    """Upgrade the schema to the newest numbered migration; returns the revision."""
    from alembic import command
    from alembic.config import Config
    from alembic.runtime.migration import MigrationContext

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "head")
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision() or ""
