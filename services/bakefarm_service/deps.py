"""Dependencies: the farm state and who is calling.  Routers use the aliases only.

Credentials are ``Authorization: Bearer <token>``.  No token, one the farm does not know,
or a revoked artist token -> 401.  A known token of the wrong kind (a worker session on a
submit endpoint, the registration secret anywhere but registration, another worker's id, an
artist token on a worker call) -> 403.

The kinds (docs/protocol.md, "Credentials and scopes"): the workers' registration secret, a
worker's session token, the shared submit token (submit, upload, cancel any bake, read) and the
named artist tokens (``bakefarm artist add``): submit, upload, cancel the bakes that artist
submitted, read -- never a worker's calls.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from .state import FarmState

__all__ = ["State", "WorkerSessionAuth", "SubmitAuth", "RegisterAuth", "ReadAuth", "Caller", "ARTIST_SCOPE"]

_bearer = HTTPBearer(auto_error=False,
                     description="worker token, worker session token, submit token or an artist token")

#: what a 403 tells an artist token (the whole scope, so the artist knows what is left)
ARTIST_SCOPE = ("an artist token may submit bakes, upload blobs, cancel the bakes its artist submitted "
                "and read the farm")


@dataclass(frozen=True)
class Caller:
    kind: str  # "register" | "submit" | "worker" | "artist" | "viewer" (read-only)
    worker_id: str | None = None
    artist: str | None = None  # an artist token's name (kind "artist")


async def get_state(request: Request) -> FarmState:
    return request.app.state.farm


State = Annotated[FarmState, Depends(get_state)]


def _unauthorised(why: str) -> HTTPException:
    return HTTPException(401, detail=why, headers={"WWW-Authenticate": "Bearer"})


def identify(st: FarmState, creds: HTTPAuthorizationCredentials | None) -> Caller:
    if creds is None or not creds.credentials:
        raise _unauthorised("missing credentials (Authorization: Bearer <token>)")
    token = creds.credentials
    s = st.settings
    if hmac.compare_digest(token.encode(), s.submit_token.get_secret_value().encode()):
        return Caller("submit")
    if hmac.compare_digest(token.encode(), s.worker_token.get_secret_value().encode()):
        return Caller("register")
    if s.viewer_token is not None and hmac.compare_digest(token.encode(), s.viewer_token.get_secret_value().encode()):
        return Caller("viewer")  # reads only (the dashboard): every write answers 403
    wid = st.farm.worker_for_token(token)
    if wid is not None:
        return Caller("worker", wid)
    # read from the database on every call (no cache): `bakefarm artist revoke` runs in another
    # process, and its token must stop working at once
    artist = st.farm.artist_for_token(token)
    if artist is not None:
        name, revoked = artist
        if revoked:
            raise _unauthorised(f"the artist token of {name} was revoked: `bakefarm artist add` on the "
                                "scheduler host makes a new one")
        return Caller("artist", artist=name)
    raise _unauthorised("unknown or revoked token")


Creds = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


async def _caller(request: Request, creds: Creds) -> Caller:
    return identify(request.app.state.farm, creds)


def refusal(caller: Caller, what: str) -> str:
    """The 403 detail: what the call needs, and for an artist token what it may do instead."""
    if caller.kind == "artist":
        return f"this call needs {what}: {ARTIST_SCOPE} (this one is {caller.artist}'s)"
    return f"this call needs {what}, not a {caller.kind} credential"


def _need(kinds: tuple[str, ...], what: str):
    async def dep(request: Request, creds: Creds) -> Caller:
        caller = identify(request.app.state.farm, creds)
        if caller.kind not in kinds:
            raise HTTPException(403, detail=refusal(caller, what))
        return caller

    return dep


RegisterAuth = Annotated[Caller, Depends(_need(("register",), "the farm's worker token"))]
# submit a bake, upload blobs, cancel (an artist only the bakes it submitted: the queue checks)
SubmitAuth = Annotated[Caller, Depends(_need(("submit", "artist"), "the submit token or an artist token"))]
WorkerSessionAuth = Annotated[Caller, Depends(_need(("worker",), "a worker session token"))]
ReadAuth = Annotated[Caller, Depends(_caller)]  # any valid credential
