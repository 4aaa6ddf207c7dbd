"""Blobs by sha256.  The path parameter must be 64 lower-case hex digits (422 otherwise), and
the store builds paths only from such names, so no request can reach outside the store."""

from __future__ import annotations

import hashlib
from typing import Annotated

from fastapi import APIRouter, Path, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, StreamingResponse

from bakefarm.store import BlobNotFound

from ..deps import ReadAuth, State, SubmitAuth
from ..schemas import BlobMissing, BlobPublic, BlobQuery, Problem
from .common import API, SHA256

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
                       403: {"model": Problem}, 422: {"model": Problem}})
async def put_blob(sha256: Sha, request: Request, st: State, _: SubmitAuth):
    if await run_in_threadpool(st.store.has, sha256):
        n = await run_in_threadpool(st.store.size, sha256)
        async for _chunk in request.stream():
            pass
        return JSONResponse(status_code=200, content={"sha256": sha256, "size": n})
    h, chunks, n = hashlib.sha256(), [], 0
    limit = st.settings.max_blob_bytes
    async for chunk in request.stream():
        n += len(chunk)
        if n > limit:
            return JSONResponse(status_code=422, content={"detail": f"more than {limit} bytes", "field": "body"})
        h.update(chunk)
        chunks.append(chunk)
    if h.hexdigest() != sha256:
        return JSONResponse(status_code=422, content={"detail": f"the body hashes to {h.hexdigest()}, not {sha256}",
                                                      "field": "body"})
    await run_in_threadpool(st.store.put_bytes, b"".join(chunks), sha256)
    return BlobPublic(sha256=sha256, size=n)


@router.post("/blobs/missing", response_model=BlobMissing, responses={401: {"model": Problem},
                                                                     403: {"model": Problem}})
async def missing_blobs(body: BlobQuery, st: State, _: SubmitAuth) -> BlobMissing:
    return BlobMissing(missing=await run_in_threadpool(st.store.missing, body.sha256))
