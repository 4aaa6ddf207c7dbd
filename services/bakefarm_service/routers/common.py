from __future__ import annotations

import asyncio
import functools
from collections.abc import Callable
from typing import Any

from fastapi import HTTPException, Request

from bakefarm.queue.machine import FarmError
from bakefarm.store import BlobWriter, StoreUnavailable

from ..problems import ProblemResponse, errors, problem

__all__ = ["API", "errors", "problem", "http_error", "store_unavailable", "off_loop", "stream_body_into"]

API = "/api/v1"
LEASE_ID = r"^[0-9a-f]{32}$"
WORKER_ID = r"^[0-9a-f]{32}$"
SHA256 = r"^[0-9a-f]{64}$"
#: seconds a client should wait before retrying a write the store could not take
STORE_RETRY_AFTER_S = 30
_FLUSH_BYTES = 1 << 20  # request-body bytes gathered before one write to the spool file

def http_error(e: FarmError) -> HTTPException:
    return HTTPException(e.status, detail=str(e), headers={"X-Error-Field": e.field} if e.field else None)


def store_unavailable(e: StoreUnavailable) -> ProblemResponse:
    """507: the store is full or read-only -- nothing was stored, try again later (workers
    retry every 5xx with back-off)."""
    return problem(507, f"{e}: retry later", "store", {"Retry-After": str(STORE_RETRY_AFTER_S)})


async def store_unavailable_handler(request: Request, exc: StoreUnavailable) -> ProblemResponse:
    return store_unavailable(exc)


def declared_length(request: Request) -> int | None:
    cl = request.headers.get("content-length")
    return int(cl) if cl is not None and cl.isdigit() else None


async def off_loop(st, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
    """Run a heavy database call (a bake's creation, its job list) on the state's database
    thread pool even on SQLite, where FarmState.run calls on the event loop: the loop keeps
    answering /health and leases meanwhile (SQLite's WAL lets reads run beside the writer)."""
    loop = asyncio.get_running_loop()
    return await loop.run_in_executor(st.executor, functools.partial(fn, *args, **kw))


async def stream_body_into(request: Request, writer: BlobWriter) -> None:
    """Feed the request body to ``writer`` (which hashes, bounds and spools it to a file)
    in blocks of about 1 MiB, each written off the event loop: the body never sits in memory."""
    loop = asyncio.get_running_loop()
    pending: list[bytes] = []
    size = 0

    async def flush():
        nonlocal pending, size
        if pending:
            block = b"".join(pending)
            pending, size = [], 0
            await loop.run_in_executor(None, writer.write, block)

    async for chunk in request.stream():
        pending.append(chunk)
        size += len(chunk)
        if size >= _FLUSH_BYTES:
            await flush()
    await flush()
