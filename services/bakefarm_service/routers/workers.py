"""Worker calls: register, lease (long poll), heartbeat, result, failure, sign-off."""

from __future__ import annotations

import asyncio
import hashlib
import random
from typing import Annotated

from fastapi import APIRouter, Header, HTTPException, Path, Query, Request, Response
from fastapi.responses import JSONResponse

from bakefarm.queue.machine import FarmError

from ..deps import RegisterAuth, State, WorkerSessionAuth
from ..logs import log
from ..schemas import (FailureCreate, FailurePublic, HeartbeatCreate, HeartbeatPublic, LeasePublic, Problem,
                       ResultPublic, WorkerCreate, WorkerPublic, WorkerSession)
from ..state import iso
from ..verify import ResultInvalid, verify_result
from .common import API, LEASE_ID, SHA256, WORKER_ID, http_error

router = APIRouter(prefix=API, tags=["workers"])
_errors = {401: {"model": Problem}, 403: {"model": Problem}}
JITTER = 0.2
WorkerId = Annotated[str, Path(pattern=WORKER_ID)]
LeaseId = Annotated[str, Path(pattern=LEASE_ID)]


def _own(caller, worker_id: str) -> None:
    if caller.worker_id != worker_id:
        raise HTTPException(403, detail="this session belongs to another worker")


@router.post("/workers/register", status_code=201, response_model=WorkerSession, responses=_errors)
async def register(body: WorkerCreate, st: State, _: RegisterAuth) -> WorkerSession:
    wid, token = await st.run(st.farm.register_worker, body.name, body.hostname, body.version, body.threads)
    log.info("worker registered", extra={"event": "worker_registered", "worker_id": wid, "worker_name": body.name,
                                         "hostname": body.hostname, "version": body.version})
    return WorkerSession(worker_id=wid, session_token=token, heartbeat_interval_s=st.settings.heartbeat_interval_s,
                         lease_seconds=st.settings.lease_seconds)


@router.get("/workers", response_model=list[WorkerPublic])
async def list_workers(st: State) -> list[WorkerPublic]:
    rows = await st.run(st.farm.list_workers)
    return [WorkerPublic(worker_id=r["id"], name=r["name"], hostname=r["hostname"], version=r["version"],
                         threads=r["threads"], registered_at=iso(r["registered_at"]), last_seen=iso(r["last_seen"]),
                         state=r["state"], online=r["online"], signed_off=r["signed_off"], job_id=r["job_id"])
            for r in rows]


@router.post("/workers/{worker_id}/lease", response_model=LeasePublic,
             responses={**_errors, 204: {"description": "no job came within the wait"}})
async def lease(worker_id: WorkerId, request: Request, caller: WorkerSessionAuth,
                wait: Annotated[float, Query(ge=0, le=60, description="long poll, seconds")] = 0.0):
    _own(caller, worker_id)
    st = request.app.state.farm
    loop = asyncio.get_running_loop()
    wait = min(wait, st.settings.max_wait_s)
    start = loop.time()
    deadline = start + wait * (1.0 - JITTER * random.random())
    with st.metrics.long_polls.track_inprogress():
        return await _lease_or_wait(st, request, worker_id, loop, start, deadline)


async def _lease_or_wait(st, request: Request, worker_id: str, loop, start: float, deadline: float) -> Response:
    waited = False
    while True:
        ev = st.notifier.current()
        if waited and await request.is_disconnected():
            return Response(status_code=204)  # nobody to answer: lease nothing
        grant = await st.run(st.farm.lease, worker_id)
        if grant is not None and waited and await request.is_disconnected():
            await st.run(st.farm.release, worker_id, grant.lease_id, "the lease's client went away")
            return Response(status_code=204)
        if grant is not None:
            st.metrics.lease_wait.observe(loop.time() - start)
            return JSONResponse({"lease_id": grant.lease_id, "lease_expiry": iso(grant.lease_expiry),
                                 "job": grant.job})
        remaining = deadline - loop.time()
        if remaining <= 0:
            st.metrics.lease_wait.observe(loop.time() - start)
            return Response(status_code=204)
        try:
            await asyncio.wait_for(ev.wait(), timeout=min(remaining, 2.0))
        except asyncio.TimeoutError:
            pass
        waited = True


@router.post("/leases/{lease_id}/heartbeat", response_model=HeartbeatPublic,
             responses={**_errors, 404: {"model": Problem}, 409: {"model": Problem}})
async def heartbeat(lease_id: LeaseId, body: HeartbeatCreate, request: Request, caller: WorkerSessionAuth):
    st = request.app.state.farm
    try:
        action, expiry = await st.run(st.farm.heartbeat, caller.worker_id, lease_id, body.done, body.total)
    except FarmError as e:
        raise http_error(e) from None
    return JSONResponse({"action": action, "lease_expiry": iso(expiry)})


async def _read_body(request: Request, limit: int) -> bytes:
    cl = request.headers.get("content-length")
    if cl is not None and cl.isdigit() and int(cl) > limit:
        raise ResultInvalid(f"{cl} bytes exceeds the limit of {limit}", "body")
    chunks, n = [], 0
    async for chunk in request.stream():
        n += len(chunk)
        if n > limit:
            raise ResultInvalid(f"more than {limit} bytes", "body")
        chunks.append(chunk)
    return b"".join(chunks)


_RESULT_BODY = {"requestBody": {"required": True, "description": "the result EXR (docs/job-format.md)",
                                "content": {"application/octet-stream": {"schema": {"type": "string",
                                                                                    "format": "binary"}}}}}


@router.put("/leases/{lease_id}/result", status_code=201, response_model=ResultPublic, openapi_extra=_RESULT_BODY,
            responses={**_errors, 200: {"model": ResultPublic, "description": "this exact result is already recorded"},
                       404: {"model": Problem}, 409: {"model": Problem}, 422: {"model": Problem}})
async def upload_result(lease_id: LeaseId, request: Request, caller: WorkerSessionAuth,
                        x_content_sha256: Annotated[str, Header(pattern=SHA256)]):
    st = request.app.state.farm
    try:
        data = await _read_body(request, st.settings.max_result_bytes)
    except ResultInvalid as bad:
        data, too_big = None, bad
    else:
        too_big = None
    # one trip to the database thread: check the lease, verify, store, record
    try:
        status, body = await st.run(_record_upload, st, caller.worker_id, lease_id, data, too_big, x_content_sha256)
    except FarmError as e:
        raise http_error(e) from None
    if status == 201 and body.pop("assemble", None) and st.assembler is not None:
        st.assembler.kick()
    body.pop("assemble", None)
    return JSONResponse(status_code=status, content=body)


def _record_upload(st, worker_id: str, lease_id: str, data: bytes | None, too_big: ResultInvalid | None,
                   claimed: str) -> tuple[int, dict]:
    farm = st.farm
    extra = {"lease_id": lease_id, "worker_id": worker_id}

    def reject(bad: ResultInvalid) -> tuple[int, dict]:
        try:  # the job goes back to the queue (if the lease was still held)
            farm.fail(worker_id, lease_id, f"invalid result: {bad}", outcome="rejected")
        except FarmError as e:
            if e.status in (403, 404):
                raise
        log.warning("result rejected", extra={**extra, "event": "result_rejected", "detail": str(bad)})
        return 422, {"detail": f"invalid result: {bad}", "field": bad.field, "check": getattr(bad, "check", None)}

    if too_big is not None:
        return reject(too_big)
    sha = hashlib.sha256(data).hexdigest()
    if sha != claimed:
        return reject(ResultInvalid(f"the body hashes to {sha}, not {claimed}", "X-Content-SHA256"))

    def check(job) -> None:  # inside the transaction, while the lease is held
        verify_result(data, product=job.product, width=job.tile_w, height=job.tile_h, job_id=job.name)
        st.store.put_bytes(data, sha)

    try:
        outcome, assemble = farm.complete(worker_id, lease_id, sha, len(data), check=check)
    except ResultInvalid as bad:
        return reject(bad)
    except FarmError as e:
        if e.status == 409:
            log.info("late result refused", extra={**extra, "event": "result_conflict", "sha256": sha})
        raise
    return (200 if outcome == "identical" else 201), {"sha256": sha, "assemble": bool(assemble)}


@router.post("/leases/{lease_id}/failure", response_model=FailurePublic,
             responses={**_errors, 404: {"model": Problem}, 409: {"model": Problem}})
async def report_failure(lease_id: LeaseId, body: FailureCreate, st: State, caller: WorkerSessionAuth):
    try:
        state = await st.run(st.farm.fail, caller.worker_id, lease_id, body.message, bad_input=body.bad_input)
    except FarmError as e:
        raise http_error(e) from None
    return FailurePublic(state=state)


@router.post("/workers/{worker_id}/sign-off", status_code=204, responses=_errors)
async def sign_off(worker_id: WorkerId, st: State, caller: WorkerSessionAuth) -> Response:
    _own(caller, worker_id)
    await st.run(st.farm.sign_off, worker_id)
    return Response(status_code=204)
