"""The contract check: every request and response that crosses the wire, validated against
services/openapi.yaml with openapi-core (a maintained OpenAPI 3.1 validator).

:class:`WireRecorder` wraps the real app (ASGI) inside the real uvicorn server of a test: it
copies each request (method, path, query, headers, body) and its response (status, headers,
body) as they pass, and changes nothing.  :func:`check` validates them afterwards, off the
server's event loop.  A request the test sends on purpose to be refused carries the header
``X-Contract-Invalid: 1``: its request may break the spec, its answer still must not."""

from __future__ import annotations

import json
import re
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl

import yaml
from openapi_core import Config, OpenAPI
from openapi_core.testing import MockRequest, MockResponse

REPO = Path(__file__).resolve().parents[2]
SPEC_PATH = REPO / "services" / "openapi.yaml"
INVALID_ON_PURPOSE = "x-contract-invalid"
NOT_OPERATIONS = {"/openapi.json", "/docs", "/docs/oauth2-redirect", "/redoc"}


def load_spec() -> dict[str, Any]:
    return yaml.safe_load(SPEC_PATH.read_text(encoding="utf-8"))


def validator(spec: dict[str, Any]) -> OpenAPI:
    # problem+json is JSON; a binary body (``type: string, format: binary``) is checked as the
    # string of its bytes: openapi-core 0.23 has no deserializer for either by default
    return OpenAPI.from_dict(spec, config=Config(extra_media_type_deserializers={
        "application/problem+json": json.loads,
        "application/octet-stream": lambda data: data.decode("latin-1") if isinstance(data, bytes) else data,
    }))


@dataclass
class Exchange:
    method: str
    path: str
    query: str
    request_headers: dict[str, str]
    request_body: bytes = b""
    status: int | None = None
    response_headers: dict[str, str] = field(default_factory=dict)
    response_body: bytes = b""


class WireRecorder:
    """ASGI middleware: records every HTTP exchange, passes everything through unchanged."""

    def __init__(self, app):
        self.app = app
        self.exchanges: list[Exchange] = []
        self._lock = threading.Lock()

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        ex = Exchange(method=scope["method"].lower(), path=scope["path"],
                      query=scope.get("query_string", b"").decode("latin-1"),
                      request_headers={k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]})
        with self._lock:
            self.exchanges.append(ex)
        body = bytearray()
        answer = bytearray()

        async def recording_receive():
            message = await receive()
            if message["type"] == "http.request":
                body.extend(message.get("body", b""))
                ex.request_body = bytes(body)
            return message

        async def recording_send(message):
            if message["type"] == "http.response.start":
                ex.response_headers = {k.decode("latin-1").lower(): v.decode("latin-1")
                                       for k, v in message.get("headers", [])}
                ex.status = message["status"]
            if message["type"] == "http.response.body":
                answer.extend(message.get("body", b""))
                ex.response_body = bytes(answer)
            await send(message)

        await self.app(scope, recording_receive, recording_send)

    def snapshot(self) -> list[Exchange]:
        with self._lock:
            return list(self.exchanges)


@dataclass
class Verdict:
    violations: list[str]
    seen: set[tuple[str, int]]  # (operationId, status)
    seen_from_worker: set[tuple[str, int]]  # of those, sent by the C++ worker (User-Agent bakefarm-worker)
    unanswered: int  # requests whose client went away before an answer (a long poll at shutdown)


def _operations(spec: dict[str, Any]) -> list[tuple[re.Pattern[str], str, str]]:
    out = []
    for template, item in spec["paths"].items():
        rx = re.compile("^" + re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(template)) + "$")
        for method, op in item.items():
            out.append((rx, method, op["operationId"]))
    return out


def check(exchanges: list[Exchange], spec: dict[str, Any] | None = None) -> Verdict:
    spec = spec if spec is not None else load_spec()
    api = validator(spec)
    ops = _operations(spec)
    violations: list[str] = []
    seen: set[tuple[str, int]] = set()
    from_worker: set[tuple[str, int]] = set()
    unanswered = 0
    for ex in exchanges:
        if ex.path in NOT_OPERATIONS:
            continue
        what = f"{ex.method.upper()} {ex.path}{'?' + ex.query if ex.query else ''} -> {ex.status}"
        op = next((o for rx, m, o in ops if m == ex.method and rx.match(ex.path)), None)
        if op is None:
            violations.append(f"{what}: no operation in the spec")
            continue
        if ex.status is None:
            unanswered += 1
            continue
        seen.add((op, ex.status))
        if ex.request_headers.get("user-agent", "").startswith("bakefarm-worker"):
            from_worker.add((op, ex.status))
        request = MockRequest("http://testserver", ex.method, ex.path, headers=ex.request_headers,
                              args=dict(parse_qsl(ex.query, keep_blank_values=True)),
                              data=ex.request_body or None,
                              content_type=ex.request_headers.get("content-type", "application/json"))
        on_purpose = ex.request_headers.get(INVALID_ON_PURPOSE) == "1"
        try:
            api.validate_request(request)
        except Exception as e:  # noqa: BLE001 - every kind of mismatch is a finding
            if not on_purpose:
                violations.append(f"{what}: request: {type(e).__name__}: {_why(e)}")
            elif ex.status < 400:
                violations.append(f"{what}: a request the spec refuses was answered {ex.status}")
        response = MockResponse(ex.response_body, status_code=ex.status, headers=ex.response_headers,
                                content_type=ex.response_headers.get("content-type"))
        try:
            api.validate_response(request, response)
        except Exception as e:  # noqa: BLE001
            violations.append(f"{what}: response: {type(e).__name__}: {_why(e)}; body {ex.response_body[:300]!r}")
    return Verdict(violations, seen, from_worker, unanswered)


def _why(e: BaseException) -> str:
    parts = [str(e)]
    cause = e.__cause__
    while cause is not None:
        parts.append(str(cause))
        cause = cause.__cause__
    return " <- ".join(p[:400] for p in parts)
