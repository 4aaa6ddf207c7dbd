"""Blobs by sha256.  The path parameter must be 64 lower-case hex digits (422 otherwise), and
the store builds paths only from such names, so no request can reach outside the store."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, StreamingResponse

from bakefarm.store import BlobHashMismatch, BlobNotFound, BlobTooLarge, StoreUnavailable

from ..deps import ReadAuth, State, SubmitAuth
from ..schemas import BlobMissing, BlobPublic, BlobQuery, Problem
from .common import API, SHA256, declared_length, problem, store_unavailable, stream_body_into

router = APIRouter(prefix=API, tags=["blobs"])
Sha = Annotated[str, Path(pattern=SHA256, description="64 lower-case hex digits")]


@router.get("/blobs/{sha256}", response_class=StreamingResponse,
            responses={200: {"content": {"application/octet-stream": {}}}, 401: {"model": Problem},
                       404: {"model": Problem}})
async def get_blob(sha256: Sha, st: State, _: ReadAuth):
    size = await run_in_threadpool(st.store.size, sha256)
    if size is None:
        return JSONResponse(status_code=404, content={"detail": f"no blob {sha256}", "field": "sha256"})
    try:
        f = await run_in_threadpool(st.store.open, sha256)
    except BlobNotFound:
        return JSONResponse(status_code=404, content={"detail": f"no blob {sha256}", "field": "sha256"})

    def chunks():
        with f:
            for block in iter(lambda: f.read(1 << 20), b""):
                yield block

    return StreamingResponse(chunks(), media_type="application/octet-stream",
                             headers={"Content-Length": str(size), "X-Content-SHA256": sha256})


_BLOB_BODY = {"requestBody": {"required": True, "content": {"application/octet-stream": {
    "schema": {"type": "string", "format": "binary"}}}}}


@router.put("/blobs/{sha256}", status_code=201, response_model=BlobPublic, openapi_extra=_BLOB_BODY,
            responses={200: {"model": BlobPublic, "description": "already stored"}, 401: {"model": Problem},
                       403: {"model": Problem}, 413: {"model": Problem, "description": "larger than max_blob_bytes"},
                       422: {"model": Problem},
                       507: {"model": Problem, "description": "the store is full or read-only: retry later "
                                                              "(Retry-After)"}})
async def put_blob(sha256: Sha, request: Request, st: State, _: SubmitAuth):
    """The body is streamed to a temporary file in the store while it is hashed, and moved
    into place only when its hash is ``sha256``: memory stays flat whatever the size."""
    limit = st.settings.max_blob_bytes
    declared = declared_length(request)
    if declared is not None and declared > limit:
        return problem(413, f"Content-Length {declared} is more than the limit of {limit} bytes "
                            "(BAKEFARM_MAX_BLOB_BYTES)", "body")
    if await run_in_threadpool(st.store.has, sha256):
        n = await run_in_threadpool(st.store.size, sha256)
        async for _chunk in request.stream():
            pass
        return JSONResponse(status_code=200, content={"sha256": sha256, "size": n})
    try:
        writer = await run_in_threadpool(st.store.writer, sha256, limit)
        try:
            await stream_body_into(request, writer)
            await run_in_threadpool(writer.commit)
        finally:
            await run_in_threadpool(writer.close)
    except BlobTooLarge:
        return problem(413, f"the body is more than the limit of {limit} bytes (BAKEFARM_MAX_BLOB_BYTES)", "body")
    except BlobHashMismatch as e:
        return problem(422, str(e), "body")
    except StoreUnavailable as e:
        return store_unavailable(e)
    return BlobPublic(sha256=sha256, size=writer.size)


@router.post("/blobs/missing", response_model=BlobMissing, responses={401: {"model": Problem},
                                                                     403: {"model": Problem}})
async def missing_blobs(body: BlobQuery, st: State, _: SubmitAuth) -> BlobMissing:
    return BlobMissing(missing=await run_in_threadpool(st.store.missing, body.sha256))
