"""Error answers: one schema, RFC 9457 problem details (``application/problem+json``).

Every error the app sends is made here: :func:`problem` for the routers, the exception handlers
for what FastAPI and Starlette raise themselves (401/403 from the credential checks, 404/405 for
unknown routes, 422 for a request the schema refuses), and :func:`document_problems` writes the
one ``Problem`` schema into every error response of the OpenAPI document, so the spec says what
a client will get."""

from __future__ import annotations

import copy
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from .schemas import FieldError, Problem

__all__ = ["PROBLEM_JSON", "ProblemResponse", "problem", "errors", "install_handlers", "document_problems"]

PROBLEM_JSON = "application/problem+json"
_REF = {"schema": {"$ref": "#/components/schemas/Problem"}}
_RETRY_AFTER = {"Retry-After": {"description": "seconds to wait before trying again",
                                "schema": {"type": "integer"}}}
# What each error status means on this API (docs/protocol.md); a route may say more.
MEANING = {
    400: "the body cannot be parsed as its content type says (not JSON)",
    401: "missing or unknown credentials (WWW-Authenticate: Bearer)",
    403: "credentials of the wrong kind, or another worker's lease or session",
    404: "no such thing",
    409: "conflict: the worker no longer holds the lease, or the bake is not in a state for it",
    413: "the body is larger than the limit",
    422: "the request does not match the schema (errors lists every reason; field names the first), "
         "or its content is refused (detail says why)",
    503: "the database or the store is unavailable (field names which; Retry-After)",
    507: "the store is full or read-only: nothing was stored, retry later (Retry-After)",
}


class ProblemResponse(JSONResponse):
    media_type = PROBLEM_JSON


def _title(status: int) -> str:
    try:
        return HTTPStatus(status).phrase
    except ValueError:
        return "Error"


def problem(status: int, detail: str, field: str | None = None, headers: dict[str, str] | None = None,
            **extensions: Any) -> ProblemResponse:
    """The one way an error answer is made: ``{type, title, status, detail, field, ...}``."""
    body = Problem(title=_title(status), status=status, detail=str(detail), field=field, **extensions)
    content = body.model_dump(mode="json")
    for key in ("check", "errors"):  # extension members only where they say something
        if content[key] is None:
            del content[key]
    return ProblemResponse(status_code=status, content=content, headers=headers)


def errors(*codes: int, **described: str) -> dict[int | str, dict[str, Any]]:
    """``responses=`` of a route: each error status with its meaning (``e409="..."`` overrides)."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        d: dict[str, Any] = {"description": described.get(f"e{code}", MEANING.get(code, _title(code))),
                             "content": {PROBLEM_JSON: copy.deepcopy(_REF)}}
        if code in (503, 507):
            d["headers"] = copy.deepcopy(_RETRY_AFTER)
        out[code] = d
    return out


def install_handlers(app: FastAPI) -> None:
    @app.exception_handler(StarletteHTTPException)  # FastAPI's HTTPException is a subclass
    async def _http_error(request: Request, exc: StarletteHTTPException) -> ProblemResponse:
        headers = dict(exc.headers or {})
        field = headers.pop("X-Error-Field", None)
        return problem(exc.status_code, str(exc.detail), field, headers or None)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> ProblemResponse:
        errs = exc.errors()
        first = errs[0] if errs else {}
        loc = [str(p) for p in first.get("loc", ()) if p not in ("body",)]
        field = ".".join(loc) if loc else None
        detail = f"{field}: {first.get('msg')}" if field else str(first.get("msg", "invalid request"))
        issues = [FieldError(loc=[p if isinstance(p, int) else str(p) for p in e.get("loc", ())],
                             msg=str(e.get("msg")), type=str(e.get("type"))) for e in errs]
        return problem(422, detail, field, errors=issues)


def document_problems(doc: dict[str, Any]) -> dict[str, Any]:
    """Every error response of ``doc`` (an OpenAPI document FastAPI wrote) answers a Problem as
    application/problem+json; FastAPI's own 422 schema (HTTPValidationError) is replaced."""
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
    problem_schema = Problem.model_json_schema(ref_template="#/components/schemas/{model}", mode="serialization")
    schemas.update(problem_schema.pop("$defs", {}))
    schemas["Problem"] = problem_schema
    for path_item in doc.get("paths", {}).values():
        for op in path_item.values():
            for code, response in op.get("responses", {}).items():
                if str(code).isdigit() and int(code) >= 400:
                    if response.get("description") == "Validation Error":  # FastAPI's default 422
                        response["description"] = MEANING[422]
                    response["content"] = {PROBLEM_JSON: copy.deepcopy(_REF)}
    doc["components"] = dict(sorted(doc["components"].items()))
    doc["components"]["schemas"] = dict(sorted(schemas.items()))
    return doc
