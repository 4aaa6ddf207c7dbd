"""Worker calls: register, lease (long poll), heartbeat, result, failure, sign-off."""

from __future__ import annotations

import asyncio
import hashlib
import random
from typing import Annotated

from fastapi import APIRouter, Header, HTTPException, Path, Query, Request, Response
from pydantic import ValidationError

from bakefarm.farm.verify import ResultInvalid, verify_result
from bakefarm.queue.machine import MAX_BATCH, FarmError

from ..deps import RegisterAuth, State, WorkerSessionAuth
from ..logs import log
from ..schemas import (
    JOB_DOCUMENT,
    FailureCreate,
    FailurePublic,
    HeartbeatBatchCreate,
    HeartbeatBatchPublic,
    HeartbeatCreate,
    HeartbeatPublic,
    LeaseBeatPublic,
    LeasedJob,
    LeasePublic,
    ResultPublic,
    WorkerCreate,
    WorkerPublic,
    WorkerSession,
)
from ..state import iso
from .common import API, LEASE_ID, SHA256, WORKER_ID, errors, http_error, problem

router = APIRouter(prefix=API, tags=["workers"])
JITTER = 0.2
WorkerId = Annotated[str, Path(pattern=WORKER_ID)]
LeaseId = Annotated[str, Path(pattern=LEASE_ID)]


def _own(caller, worker_id: str) -> None:
    if caller.worker_id != worker_id:
        raise HTTPException(403, detail="this session belongs to another worker")


@router.post("/workers/register", status_code=201, response_model=WorkerSession, operation_id="registerWorker",
             responses=errors(400, 401, 403, 422))
async def register(body: WorkerCreate, st: State, _: RegisterAuth) -> WorkerSession:
    wid, token = await st.run(st.farm.register_worker, body.name, body.hostname, body.version, body.threads)
    log.info("worker registered", extra={"event": "worker_registered", "worker_id": wid, "worker_name": body.name,
                                         "hostname": body.hostname, "version": body.version})
    return WorkerSession(worker_id=wid, session_token=token, heartbeat_interval_s=st.settings.heartbeat_interval_s,
                         lease_seconds=st.settings.lease_seconds)


@router.get("/workers", response_model=list[WorkerPublic], operation_id="listWorkers")
async def list_workers(st: State) -> list[WorkerPublic]:
    rows = await st.run(st.farm.list_workers)
    return [WorkerPublic(worker_id=r["id"], name=r["name"], hostname=r["hostname"], version=r["version"],
                         threads=r["threads"], registered_at=iso(r["registered_at"]), last_seen=iso(r["last_seen"]),
                         state=r["state"], online=r["online"], signed_off=r["signed_off"], job_id=r["job_id"],
                         blocklisted_bakes=r["blocklisted_bakes"], excluded_jobs=r["excluded_jobs"])
            for r in rows]


@router.post("/workers/{worker_id}/lease", response_model=LeasePublic, operation_id="leaseJob",
             response_model_exclude_unset=True,  # the job document's optional keys stay absent, never null
             responses={204: {"description": "no job came within the wait"}, **errors(401, 403, 422)})
async def lease(worker_id: WorkerId, request: Request, caller: WorkerSessionAuth,
                wait: Annotated[float, Query(ge=0, le=60, description="long poll, seconds")] = 0.0,
                max_jobs: Annotated[int, Query(ge=1, le=MAX_BATCH, description=(
                    "take up to this many jobs of one bake, each with its own lease (the answer's `more`); "
                    "for jobs of a fraction of a second"))] = 1):
    _own(caller, worker_id)
    return await lease_answer(request.app.state.farm, request, worker_id, wait, max_jobs)


async def lease_answer(st, request: Request, worker_id: str, wait: float,
                       max_jobs: int = 1) -> LeasePublic | Response:
    """The lease of an authorised worker (also hotpath.py's): a job (with ``max_jobs`` > 1 up to
    that many), or 204 after the wait."""
    loop = asyncio.get_running_loop()
    wait = min(wait, st.settings.max_wait_s)
    start = loop.time()
    deadline = start + wait * (1.0 - JITTER * random.random())
    with st.metrics.long_polls.track_inprogress():
        return await _lease_or_wait(st, request, worker_id, loop, start, deadline, max_jobs)


async def _lease_or_wait(st, request: Request, worker_id: str, loop, start: float,
                         deadline: float, max_jobs: int) -> LeasePublic | Response:
    waited = False
    while True:
        ev = st.notifier.current()
        if waited and await request.is_disconnected():
            return Response(status_code=204)  # nobody to answer: lease nothing
        grants = await (_lease_after_wait(st, worker_id, max_jobs) if waited else _lease(st, worker_id, max_jobs))
        if grants and waited and await request.is_disconnected():
            for grant in grants:
                await st.run(st.farm.release, worker_id, grant.lease_id, "the lease's client went away")
            return Response(status_code=204)
        leased = []
        for grant in grants:
            try:
                job = JOB_DOCUMENT.validate_python(grant.job)
            except ValidationError as e:
                await _refuse_job(st, worker_id, grant.lease_id, e)
                continue
            leased.append(LeasedJob(lease_id=grant.lease_id, lease_expiry=iso(grant.lease_expiry), job=job))
        if leased:
            st.metrics.lease_wait.observe(loop.time() - start)
            first, more = leased[0], ({"more": leased[1:]} if max_jobs > 1 else {})
            return LeasePublic(lease_id=first.lease_id, lease_expiry=first.lease_expiry, job=first.job, **more)
        if grants:
            continue  # every job leased was refused: lease the next ones
        remaining = deadline - loop.time()
        if remaining <= 0:
            st.metrics.lease_wait.observe(loop.time() - start)
            return Response(status_code=204)
        try:
            await asyncio.wait_for(ev.wait(), timeout=min(remaining, 2.0))
        except TimeoutError:
            pass
        waited = True


async def _lease(st, worker_id: str, max_jobs: int = 1) -> list:
    """Jobs for the worker, or []; [] marks the queue empty (Notifier.found_empty)."""
    n = st.notifier
    generation, asked_at = n.generation, n.loop.time()
    if max_jobs == 1:
        grant = await st.run(st.farm.lease, worker_id)
        grants = [] if grant is None else [grant]
    else:
        grants = await st.run(st.farm.lease_batch, worker_id, max_jobs)
    if not grants:
        n.found_empty(generation, asked_at)
    return grants


async def _lease_after_wait(st, worker_id: str, max_jobs: int = 1) -> list:
    """The lease of a woken long poll: [] without asking while the queue is marked empty, and at
    most as many asking at once as the database has threads (the rest see the mark they leave)."""
    n = st.notifier
    if n.known_empty():
        return []
    async with n.probes:
        return [] if n.known_empty() else await _lease(st, worker_id, max_jobs)


async def _refuse_job(st, worker_id: str, lease_id: str, e: ValidationError) -> None:
    """A stored job document the protocol's schema refuses (a scheduler bug, or a job queued by
    an older scheduler) is never sent: the job fails at once, saying which field, instead of
    every lease of it answering 500 for ever."""
    first = e.errors()[0]
    where = ".".join(str(p) for p in first["loc"])
    why = f"the job document does not match the protocol's schema (services/openapi.yaml): {where}: {first['msg']}"
    log.error("job document refused", extra={"event": "job_document_invalid", "lease_id": lease_id,
                                             "worker_id": worker_id, "detail": why})
    try:
        await st.run(st.farm.fail, worker_id, lease_id, why, bad_input=True)
    except FarmError:  # the lease ended meanwhile: the next lease finds the job again
        pass


@router.post("/leases/{lease_id}/heartbeat", response_model=HeartbeatPublic, operation_id="heartbeat",
             responses=errors(400, 401, 403, 404, 409, 422, e409="the worker no longer holds the lease: drop the job"))
async def heartbeat(lease_id: LeaseId, body: HeartbeatCreate, request: Request,
                    caller: WorkerSessionAuth) -> HeartbeatPublic:
    st = request.app.state.farm
    try:
        action, expiry = await st.run(st.farm.heartbeat, caller.worker_id, lease_id, body.done, body.total)
    except FarmError as e:
        raise http_error(e) from None
    return HeartbeatPublic(action=action, lease_expiry=iso(expiry))


@router.post("/leases/heartbeat", response_model=HeartbeatBatchPublic, operation_id="heartbeatLeases",
             responses=errors(400, 401, 403, 422))
async def heartbeat_leases(body: HeartbeatBatchCreate, request: Request,
                           caller: WorkerSessionAuth) -> HeartbeatBatchPublic:
    """Extend several of the caller's leases at once; each answered on its own (a lease lost
    answers 409 in its place and does not fail the others)."""
    return await heartbeat_batch_answer(request.app.state.farm, caller.worker_id, body)


async def heartbeat_batch_answer(st, worker_id: str, body: HeartbeatBatchCreate) -> HeartbeatBatchPublic:
    """Also hotpath.py's."""
    beats = [(b.lease_id, b.done, b.total) for b in body.leases]
    answers = await st.run(st.farm.heartbeat_batch, worker_id, beats)
    return HeartbeatBatchPublic(leases=[
        LeaseBeatPublic(lease_id=a.lease_id, status=a.status, action=a.action, lease_expiry=iso(a.lease_expiry),
                        detail=a.detail) for a in answers])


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
            operation_id="uploadResult",
            responses={200: {"model": ResultPublic, "description": "this exact result is already recorded"},
                       **errors(401, 403, 404, 409, 422, 507,
                                e409="the worker no longer holds the lease: the result is refused",
                                e422="the result is refused (check names the rule; the job is queued again), "
                                     "or the request does not match the schema")})
async def upload_result(lease_id: LeaseId, request: Request, response: Response, caller: WorkerSessionAuth,
                        x_content_sha256: Annotated[str, Header(pattern=SHA256)]) -> ResultPublic | Response:
    try:
        status, body = await result_answer(request.app.state.farm, request, caller.worker_id, lease_id,
                                           x_content_sha256)
    except FarmError as e:
        raise http_error(e) from None
    if isinstance(body, Response):  # refused: a problem
        return body
    response.status_code = status
    return body


async def result_answer(st, request: Request, worker_id: str, lease_id: str,
                        claimed: str) -> tuple[int, ResultPublic | Response]:
    """Read, verify, store and record an authorised worker's upload (also hotpath.py's)."""
    try:
        data = await _read_body(request, st.settings.max_result_bytes)
    except ResultInvalid as bad:
        data, too_big = None, bad
    else:
        too_big = None
    # one trip to the database thread: check the lease, verify, store, record
    status, body = await st.run(_record_upload, st, worker_id, lease_id, data, too_big, claimed)
    if isinstance(body, Response):
        return status, body
    sha, assemble = body
    if status == 201 and assemble and st.assembler is not None:
        st.assembler.kick()
    return status, ResultPublic(sha256=sha)


def _record_upload(st, worker_id: str, lease_id: str, data: bytes | None, too_big: ResultInvalid | None,
                   claimed: str) -> tuple[int, tuple[str, bool] | Response]:
    farm = st.farm
    extra = {"lease_id": lease_id, "worker_id": worker_id}

    def reject(bad: ResultInvalid) -> tuple[int, Response]:
        try:  # the job goes back to the queue (if the lease was still held)
            farm.fail(worker_id, lease_id, f"invalid result: {bad}", outcome="rejected")
        except FarmError as e:
            if e.status in (403, 404):
                raise
        log.warning("result rejected", extra={**extra, "event": "result_rejected", "detail": str(bad)})
        return 422, problem(422, f"invalid result: {bad}", bad.field, check=getattr(bad, "check", None))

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
    return (200 if outcome == "identical" else 201), (sha, bool(assemble))


@router.post("/leases/{lease_id}/failure", response_model=FailurePublic, operation_id="reportFailure",
             responses=errors(400, 401, 403, 404, 409, 422))
async def report_failure(lease_id: LeaseId, body: FailureCreate, st: State, caller: WorkerSessionAuth) -> FailurePublic:
    try:
        state = await st.run(st.farm.fail, caller.worker_id, lease_id, body.message, bad_input=body.bad_input)
    except FarmError as e:
        raise http_error(e) from None
    return FailurePublic(state=state)


@router.post("/workers/{worker_id}/sign-off", status_code=204, operation_id="signOff",
             responses=errors(401, 403, 422))
async def sign_off(worker_id: WorkerId, st: State, caller: WorkerSessionAuth) -> Response:
    _own(caller, worker_id)
    await st.run(st.farm.sign_off, worker_id)
    return Response(status_code=204)
