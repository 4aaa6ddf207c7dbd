"""Dependencies: the farm state and who is calling.  Routers use the aliases only.

Credentials are ``Authorization: Bearer <token>``.  No token, or one the farm does not
know -> 401.  A known token of the wrong kind (a worker session on a submit endpoint,
the registration secret anywhere but registration, another worker's id) -> 403.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from .state import FarmState

__all__ = ["State", "WorkerSessionAuth", "SubmitAuth", "RegisterAuth", "ReadAuth", "Caller"]

_bearer = HTTPBearer(auto_error=False, description="worker token, worker session token or submit token")


@dataclass(frozen=True)
class Caller:
    kind: str  # "register" | "submit" | "worker" | "artist"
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
    wid = st.farm.worker_for_token(token)
    if wid is not None:
        return Caller("worker", wid)
    raise _unauthorised("unknown or revoked token")


Creds = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


async def _caller(request: Request, creds: Creds) -> Caller:
    return identify(request.app.state.farm, creds)


def _need(kind: str, what: str):
    async def dep(request: Request, creds: Creds) -> Caller:
        caller = identify(request.app.state.farm, creds)
        if caller.kind != kind:
            raise HTTPException(403, detail=f"this call needs {what}, not a {caller.kind} credential")
        return caller

    return dep


RegisterAuth = Annotated[Caller, Depends(_need("register", "the farm's worker token"))]
SubmitAuth = Annotated[Caller, Depends(_need("submit", "the submit token"))]
WorkerSessionAuth = Annotated[Caller, Depends(_need("worker", "a worker session token"))]
ReadAuth = Annotated[Caller, Depends(_caller)]  # any valid credential
