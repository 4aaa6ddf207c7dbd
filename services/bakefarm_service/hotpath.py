"""The three calls every job makes -- lease, heartbeat, result upload (and the batch heartbeat
of a worker holding several leases) -- answered without
FastAPI's routing, dependency solving and response re-validation, which cost more CPU than the
queue's own work on a tiny job (issue 14's profile: a third of the scheduler's time per cycle).

An ASGI middleware inside the app: it answers a request only when it is well-formed and comes
from a worker session that owns it -- the same functions as the FastAPI routes do the work
(``lease_answer``, ``result_answer``, ``Farm.heartbeat``), and the answers are the routes'
models serialised the same way.  Anything else (no or another credential, a path, query, header
or body the routes' schemas might refuse) goes to FastAPI untouched (a body already read is
replayed), so every refusal, its status and its problem+json are the routes' own.  The routes
stay the documentation: services/openapi.yaml is generated from them, and the contract and fuzz
tests check this path's answers on the wire.
"""

from __future__ import annotations

import re

from pydantic import ValidationError
from starlette.requests import Request
from starlette.responses import Response

from bakefarm.queue.machine import MAX_BATCH, FarmError
from bakefarm.store import StoreUnavailable

from .problems import problem
from .routers.common import API, store_unavailable
from .routers.workers import heartbeat_batch_answer, lease_answer, result_answer
from .schemas import HeartbeatBatchCreate, HeartbeatCreate, HeartbeatPublic
from .state import iso

__all__ = ["HotPaths"]

_ID = "([0-9a-f]{32})"  # routers/common.py: WORKER_ID, LEASE_ID
_LEASE = re.compile(f"{API}/workers/{_ID}/lease")
_HEARTBEAT = re.compile(f"{API}/leases/{_ID}/heartbeat")
_HEARTBEATS = f"{API}/leases/heartbeat"
_RESULT = re.compile(f"{API}/leases/{_ID}/result")
# what the route's queries surely take: wait (a float), then max_jobs (its bound checked below)
_WAIT = re.compile(rb"(?:wait=(\d{1,2}(?:\.\d{1,9})?))?(?:(?:^|(?<=\d)&)max_jobs=([1-9]\d?))?")
_SHA256 = re.compile(rb"[0-9a-f]{64}")
_JSON = (b"content-type", b"application/json")


class HotPaths:
    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] == "http":
            method, path = scope["method"], scope["path"]
            if method == "POST":
                m = _LEASE.fullmatch(path)
                if m is not None:
                    receive = await _lease(scope, receive, send, m.group(1))
                else:
                    m = _HEARTBEAT.fullmatch(path)
                    if m is not None:
                        receive = await _heartbeat(scope, receive, send, m.group(1))
                    elif path == _HEARTBEATS:
                        receive = await _heartbeats(scope, receive, send)
            elif method == "PUT":
                m = _RESULT.fullmatch(path)
                if m is not None:
                    receive = await _result(scope, receive, send, m.group(1))
            if receive is None:  # answered
                return
        await self.app(scope, receive, send)


def _headers(scope) -> dict[bytes, bytes]:
    return dict(scope["headers"])  # names are lower case (ASGI); a repeated header: the last


def _worker(st, headers: dict[bytes, bytes]) -> str | None:
    """The worker a ``Bearer`` session token belongs to (deps.identify's answer for a worker)."""
    scheme, _, token = headers.get(b"authorization", b"").partition(b" ")
    if scheme.lower() != b"bearer" or not token:
        return None
    try:
        return st.farm.worker_for_token(token.decode("ascii"))
    except UnicodeDecodeError:
        return None


async def _json(send, status: int, body: str) -> None:
    data = body.encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [_JSON, (b"content-length", str(len(data)).encode())]})
    await send({"type": "http.response.body", "body": data})


async def _answer(scope, receive, send, response: Response) -> None:
    await response(scope, receive, send)


async def _lease(scope, receive, send, worker_id: str):
    m = _WAIT.fullmatch(scope.get("query_string", b""))
    st = scope["app"].state.farm
    if m is None or _worker(st, _headers(scope)) != worker_id:
        return receive
    wait = float(m.group(1) or 0.0)
    max_jobs = int(m.group(2) or 1)
    if wait > 60 or max_jobs > MAX_BATCH:
        return receive
    out = await lease_answer(st, Request(scope, receive), worker_id, wait, max_jobs)
    if isinstance(out, Response):
        await _answer(scope, receive, send, out)
    else:  # the route's response_model_exclude_unset: optional job keys stay absent
        await _json(send, 200, out.model_dump_json(exclude_unset=True, by_alias=True))
    return None


async def _read_all(receive) -> tuple[bytes, list]:
    """The whole body and the messages it came in (to replay them to FastAPI)."""
    messages, parts = [], []
    while True:
        msg = await receive()
        messages.append(msg)
        if msg["type"] != "http.request":
            return b"", messages  # the client went away: FastAPI sees the same
        parts.append(msg.get("body", b""))
        if not msg.get("more_body", False):
            return b"".join(parts), messages


def _replay(messages: list, receive):
    pending = list(messages)

    async def replayed():
        return pending.pop(0) if pending else await receive()

    return replayed


async def _json_request(scope, receive, model):
    """``(farm state, worker id, parsed body, None)`` of a JSON request the fast path answers, or
    ``(None, None, None, receive)`` for one it hands to the full app (not JSON, no known worker,
    a body the model rejects: the app gives those their exact error answers)."""
    headers = _headers(scope)
    st = scope["app"].state.farm
    if headers.get(b"content-type") != b"application/json":
        return None, None, None, receive
    worker_id = _worker(st, headers)
    if worker_id is None:
        return None, None, None, receive
    body, messages = await _read_all(receive)
    try:
        return st, worker_id, model.model_validate_json(body), None
    except ValidationError:
        return None, None, None, _replay(messages, receive)


async def _heartbeat(scope, receive, send, lease_id: str):
    st, worker_id, hb, fallback = await _json_request(scope, receive, HeartbeatCreate)
    if st is None:
        return fallback
    try:
        action, expiry = await st.run(st.farm.heartbeat, worker_id, lease_id, hb.done, hb.total)
    except FarmError as e:
        await _answer(scope, receive, send, problem(e.status, str(e), e.field))
        return None
    await _json(send, 200, HeartbeatPublic(action=action, lease_expiry=iso(expiry)).model_dump_json(by_alias=True))
    return None


async def _heartbeats(scope, receive, send):
    st, worker_id, batch, fallback = await _json_request(scope, receive, HeartbeatBatchCreate)
    if st is None:
        return fallback
    out = await heartbeat_batch_answer(st, worker_id, batch)
    await _json(send, 200, out.model_dump_json(by_alias=True))
    return None


async def _result(scope, receive, send, lease_id: str):
    headers = _headers(scope)
    st = scope["app"].state.farm
    claimed = headers.get(b"x-content-sha256", b"")
    if not _SHA256.fullmatch(claimed):
        return receive
    worker_id = _worker(st, headers)
    if worker_id is None:
        return receive
    request = Request(scope, receive)
    try:
        status, body = await result_answer(st, request, worker_id, lease_id, claimed.decode())
    except FarmError as e:
        await _answer(scope, receive, send, problem(e.status, str(e), e.field))
        return None
    except StoreUnavailable as e:
        await _answer(scope, receive, send, store_unavailable(e))
        return None
    if isinstance(body, Response):
        await _answer(scope, receive, send, body)
    else:
        await _json(send, status, body.model_dump_json(by_alias=True))
    return None
