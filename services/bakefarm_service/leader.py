"""Leadership: several schedulers may serve one database, and exactly one of them runs the
singletons -- the assembler and the repository watcher -- at a time.

Every scheduler serves the whole API (workers, bakes, blobs: the database is the truth, every
state change is a conditional update) and runs the lease sweep (idempotent).  Two assemblers
would assemble one bake twice and two watchers would check one commit in twice, so those run
only in the scheduler that holds the **leader lock**:

* PostgreSQL: the session-level advisory lock ``pg_try_advisory_lock(LOCK_KEY)`` held on a
  connection of its own.  PostgreSQL releases it when that session ends -- at once when the
  holder is killed (the kernel closes its socket), and after TCP keepalives give up (about
  ``KEEPALIVE_S``) when its host vanishes from the network.
* SQLite (one host): ``flock`` on ``<database>.leader``, released by the kernel when the
  holder's process ends, however it ends.

A standby tries to take the lock every ``POLL_S``; the leader checks its lock connection as
often and steps down (stops both singletons) the moment it fails, since PostgreSQL may then
have given the lock to another scheduler.  The watcher of the new leader plans from the
repository's tree, whose check-in manifests say what is already checked in, and submits
through the one bake key, so the bakes in flight are found again, not baked twice.
"""

from __future__ import annotations

import fcntl
import logging
import os
import threading
from collections.abc import Callable
from pathlib import Path

from sqlalchemy.engine import URL, make_url

__all__ = ["LOCK_KEY", "POLL_S", "Leadership", "leader_lock", "start_leadership"]

log = logging.getLogger("bakefarm.service")

LOCK_KEY = 0x62616B6566_61726D  # "bakefarm" as a 64-bit advisory lock key
POLL_S = 1.0  # how often a standby tries the lock and the leader checks it
KEEPALIVE_S = 6  # a silent peer is declared gone after about this many seconds


class PostgresLock:
    """The advisory lock on a dedicated psycopg connection (autocommit, TCP keepalives and a
    user timeout, so a vanished network is noticed in seconds on both ends)."""

    def __init__(self, url: URL):
        self.url = url.set(drivername="postgresql")
        self.conn = None

    def _connect(self):
        import psycopg

        conninfo = self.url.render_as_string(hide_password=False)
        conn = psycopg.connect(
            conninfo,
            autocommit=True,
            connect_timeout=5,
            keepalives=1,
            keepalives_idle=2,
            keepalives_interval=1,
            keepalives_count=KEEPALIVE_S - 2,
            tcp_user_timeout=KEEPALIVE_S * 1000,
            application_name="bakefarm-leader",
        )
        # the server's side of the same: a holder that vanished loses the lock in seconds
        conn.execute(
            f"SET tcp_keepalives_idle = 2; SET tcp_keepalives_interval = 1; "
            f"SET tcp_keepalives_count = {KEEPALIVE_S - 2}; SET tcp_user_timeout = {KEEPALIVE_S * 1000}"
        )
        return conn

    def try_acquire(self) -> bool:
        self.release()
        self.conn = self._connect()
        got = bool(self.conn.execute("SELECT pg_try_advisory_lock(%s)", (LOCK_KEY,)).fetchone()[0])
        if not got:
            self.release()
        return got

    def still_held(self) -> bool:
        try:
            row = self.conn.execute(
                "SELECT count(*) FROM pg_locks WHERE locktype = 'advisory' AND granted "
                "AND pid = pg_backend_pid() AND objid = %s",
                (LOCK_KEY & 0xFFFFFFFF,),
            ).fetchone()
            return bool(row and row[0])
        except Exception:  # the connection is gone: so is the lock
            return False

    def release(self) -> None:
        if self.conn is not None:
            try:
                self.conn.close()  # ends the session: PostgreSQL releases its advisory locks
            except Exception:  # pragma: no cover
                pass
            self.conn = None

    def __repr__(self) -> str:
        return f"advisory lock {LOCK_KEY} on {self.url.render_as_string(hide_password=True)}"


class FileLock:
    """``flock`` on a file beside the SQLite database."""

    def __init__(self, path: Path):
        self.path = path
        self.fd: int | None = None

    def try_acquire(self) -> bool:
        if self.fd is not None:
            return True
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return False
        self.fd = fd
        return True

    def still_held(self) -> bool:
        return self.fd is not None

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing the descriptor drops the flock
            self.fd = None

    def __repr__(self) -> str:
        return f"flock on {self.path}"


class AlwaysLock:
    """A database with no lock to share (neither PostgreSQL nor an SQLite file): one scheduler."""

    def try_acquire(self) -> bool:
        return True

    def still_held(self) -> bool:
        return True

    def release(self) -> None:
        pass

    def __repr__(self) -> str:
        return "no shared lock (a single scheduler)"


def leader_lock(database_url: str):
    """The lock for a database URL (a SQLAlchemy URL or an SQLite file path)."""
    url = make_url(database_url) if "://" in database_url else make_url(f"sqlite:///{database_url}")
    backend = url.get_backend_name()
    if backend == "postgresql":
        return PostgresLock(url)
    if backend == "sqlite" and url.database not in (None, "", ":memory:"):
        return FileLock(Path(url.database + ".leader"))
    return AlwaysLock()


class Leadership:
    """A thread that holds (or waits for) the leader lock and runs ``elected()`` when this
    scheduler becomes the leader and ``deposed()`` when it stops being one."""

    def __init__(self, lock, elected: Callable[[], None], deposed: Callable[[], None], *, poll_s: float = POLL_S):
        self.lock, self.elected, self.deposed, self.poll_s = lock, elected, deposed, poll_s
        self.is_leader = False
        self.terms = 0  # how many times this scheduler became the leader
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bakefarm-leader", daemon=True)

    def start(self) -> Leadership:
        self._step()  # the first try before the server listens: a lone scheduler leads at once
        self._thread.start()
        return self

    def _step(self) -> None:
        if self.is_leader:
            if not self.lock.still_held():
                log.warning(
                    f"lost the leader lock ({self.lock}): stopping the assembler and the watcher",
                    extra={"event": "leader_lost"},
                )
                self.is_leader = False
                self.lock.release()
                self.deposed()
            return
        try:
            got = self.lock.try_acquire()
        except Exception as e:  # database away: a standby stays one
            log.warning(
                f"cannot try the leader lock ({self.lock}): {type(e).__name__}: {e}", extra={"event": "leader_error"}
            )
            return
        if got:
            self.is_leader = True
            self.terms += 1
            log.info(
                f"leader: this scheduler runs the assembler and the watcher ({self.lock})",
                extra={"event": "leader_elected"},
            )
            self.elected()

    def _loop(self) -> None:
        while not self._stop.wait(self.poll_s):
            try:
                self._step()
            except Exception:  # pragma: no cover - keep trying
                log.exception("leadership step failed", extra={"event": "leader_error"})

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=30)
        if self.is_leader:
            self.is_leader = False
            self.deposed()
        self.lock.release()


def start_leadership(app, st, start_assembler: Callable[[], object], start_watcher: Callable[[], object]) -> Leadership:
    """Run the assembler (``st.assembler``) and the watcher (``app.state.vcs``) only while this
    scheduler holds the leader lock of its database."""

    def elected() -> None:
        st.assembler = start_assembler()
        app.state.vcs = start_watcher()

    def deposed() -> None:
        watcher, app.state.vcs = app.state.vcs, None
        assembler, st.assembler = st.assembler, None
        if watcher is not None:
            watcher.stop()
        if assembler is not None:
            assembler.stop()

    return Leadership(leader_lock(st.settings.database_url), elected, deposed).start()
