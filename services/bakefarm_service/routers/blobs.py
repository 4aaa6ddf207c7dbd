"""Blobs by sha256.  The path parameter must be 64 lower-case hex digits (422 otherwise), and
the store builds paths only from such names, so no request can reach outside the store."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from bakefarm.store import BlobHashMismatch, BlobNotFound, BlobTooLarge, StoreUnavailable

from ..deps import ReadAuth, State, SubmitAuth
from ..schemas import BlobMissing, BlobPublic, BlobQuery
from .common import API, SHA256, declared_length, errors, problem, store_unavailable, stream_body_into

router = APIRouter(prefix=API, tags=["blobs"])
Sha = Annotated[str, Path(pattern=SHA256, description="64 lower-case hex digits")]


@router.get("/blobs/{sha256}", response_class=StreamingResponse, operation_id="getBlob",
            responses={200: {"content": {"application/octet-stream": {"schema": {"type": "string",
                                                                                 "format": "binary"}}},
                             "description": "the blob's bytes (X-Content-SHA256 names them)"},
                       **errors(401, 404, 422, e404="no blob of that sha256")})
async def get_blob(sha256: Sha, st: State, _: ReadAuth):
    size = await run_in_threadpool(st.store.size, sha256)
    if size is None:
        return problem(404, f"no blob {sha256}", "sha256")
    try:
        f = await run_in_threadpool(st.store.open, sha256)
    except BlobNotFound:
        return problem(404, f"no blob {sha256}", "sha256")

    def chunks():
        with f:
            yield from iter(lambda: f.read(1 << 20), b"")

    return StreamingResponse(chunks(), media_type="application/octet-stream",
                             headers={"Content-Length": str(size), "X-Content-SHA256": sha256})


_BLOB_BODY = {"requestBody": {"required": True, "content": {"application/octet-stream": {
    "schema": {"type": "string", "format": "binary"}}}}}


@router.put("/blobs/{sha256}", status_code=201, response_model=BlobPublic, openapi_extra=_BLOB_BODY,
            operation_id="putBlob",
            responses={200: {"model": BlobPublic, "description": "already stored"},
                       **errors(401, 403, 413, 422, 507, e413="larger than max_blob_bytes",
                                e422="the body does not hash to sha256, or the request does not match the schema")})
async def put_blob(sha256: Sha, request: Request, response: Response, st: State,
                   _: SubmitAuth) -> BlobPublic | Response:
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
        response.status_code = 200
        return BlobPublic(sha256=sha256, size=n)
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


@router.post("/blobs/missing", response_model=BlobMissing, operation_id="missingBlobs",
             responses=errors(400, 401, 403, 422))
async def missing_blobs(body: BlobQuery, st: State, _: SubmitAuth) -> BlobMissing:
    return BlobMissing(missing=await run_in_threadpool(st.store.missing, body.sha256))
