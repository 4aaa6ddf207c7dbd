"""Artist tokens: one named credential per artist (``bakefarm artist add|list|revoke`` on the
scheduler host).  Only the sha256 of a token is stored; the token itself is shown once, when it
is made.  A name is never reused, even after a revoke: the bakes an artist submitted keep it
(``bakes.submitted_by``), and a new person with the same name would inherit their cancel rights.

What an artist token may do is the service's rule (services/bakefarm_service/deps.py, and
:meth:`bakefarm.queue.bakes.BakeOps.cancel_bake` for "only their own bakes")."""

from __future__ import annotations

import hmac
import re
import secrets

from sqlalchemy import insert, select, update

from .base import FarmBase, token_hash
from .errors import Conflict, Invalid, NotFound
from .models import ArtistToken

__all__ = ["ArtistOps", "ARTIST_NAME", "ARTIST_NAME_RULE", "check_artist_name"]

T = ArtistToken.__table__
ARTIST_NAME = re.compile(r"^[a-z0-9][a-z0-9._-]{0,63}$")
ARTIST_NAME_RULE = "1 to 64 of a-z 0-9 . _ -, starting with a letter or digit"
_TOKEN_BYTES = 32


def check_artist_name(name: str) -> str:
    if not ARTIST_NAME.fullmatch(name):
        raise Invalid(f"{name!r} is not an artist name ({ARTIST_NAME_RULE})", "name")
    return name


class ArtistOps(FarmBase):
    def add_artist(self, name: str) -> str:
        """A new artist token for ``name``; returns the token (only its hash is stored).
        Invalid for a bad name, Conflict for a name that exists (revoked or not)."""
        check_artist_name(name)
        token = secrets.token_urlsafe(_TOKEN_BYTES)
        now = self.clock()

        def tx(conn, events):
            old = conn.execute(select(T.c.revoked_at).where(T.c.name == name)).first()
            if old is not None:
                why = (" (revoked; names are never reused: the bakes of the old token keep it)"
                       if old.revoked_at is not None else "")
                raise Conflict(f"artist {name} already exists{why}: choose another name", "name")
            conn.execute(insert(T).values(name=name, token_hash=token_hash(token), created_at=now,
                                          revoked_at=None))
            events.append(("artist_added", {"artist": name}))

        self._tx(tx)
        return token

    def list_artists(self) -> list[dict]:
        """``[{name, created_at, revoked_at}]`` by name (never the hashes)."""
        with self.engine.connect() as conn:
            rows = conn.execute(select(T.c.name, T.c.created_at, T.c.revoked_at).order_by(T.c.name)).all()
        return [dict(r._mapping) for r in rows]

    def revoke_artist(self, name: str) -> dict:
        """The artist's token stops working (401) at once.  NotFound for an unknown name,
        Conflict for one already revoked.  Their bakes are left as they are."""
        check_artist_name(name)
        now = self.clock()

        def tx(conn, events):
            row = conn.execute(select(T.c.revoked_at).where(T.c.name == name)).first()
            if row is None:
                raise NotFound(f"no artist {name}: `bakefarm artist list` shows the names", "name")
            if row.revoked_at is not None:
                raise Conflict(f"artist {name} is already revoked", "name")
            conn.execute(update(T).where(T.c.name == name).values(revoked_at=now))
            events.append(("artist_revoked", {"artist": name}))

        self._tx(tx)
        return next(a for a in self.list_artists() if a["name"] == name)

    def artist_for_token(self, token: str) -> tuple[str, bool] | None:
        """``(name, revoked)`` of the artist whose token this is, or None.  The row is found by
        the token's hash; the hashes are compared again in constant time."""
        th = token_hash(token)
        with self.engine.connect() as conn:
            row = conn.execute(select(T.c.name, T.c.token_hash, T.c.revoked_at).where(T.c.token_hash == th)).first()
        if row is None or not hmac.compare_digest(row.token_hash.encode(), th.encode()):
            return None
        return row.name, row.revoked_at is not None
