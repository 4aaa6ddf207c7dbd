"""Bakes: submit (zone inputs by hash), list, detail, cancel."""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, Path, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from bakefarm.queue.machine import FarmError
from bakefarm.zones import AssetError

from ..deps import State, SubmitAuth
from ..logs import log
from ..schemas import AttemptPublic, BakeCreate, BakeDetail, BakePublic, JobPublic, Output, Problem, Progress
from ..state import iso
from ..zonework import ZoneInputError, bake_key, materialise, plan_bake, to_protocol
from .common import API, http_error, off_loop

router = APIRouter(prefix=API, tags=["bakes"])
BakeId = Annotated[str, Path(pattern=r"^[0-9a-f]{32}$")]


def bake_public(r: dict, *, deduplicated: bool = False) -> BakePublic:
    p = r.get("progress") or {}
    total = p.get("rows_total") or 0
    frac = (p.get("rows_done", 0.0) / total) if total else 0.0
    if r["state"] in ("assembling", "done"):
        frac = 1.0
    result = json.loads(r["result"]) if r.get("result") else None
    return BakePublic(
        bake_id=r["id"], zone=r["zone"], tod=r["tod"], product=r["product"], quality=r["quality"],
        samples=r["samples"], source=r["source"], source_ref=r["source_ref"], priority=r["priority"],
        state=r["state"], jobs=r["job_count"],
        progress=Progress(**{k: p.get(k, 0) for k in ("queued", "leased", "done", "failed", "cancelled")},
                          fraction=round(min(1.0, frac), 6)),
        created_at=iso(r["created_at"]), started_at=iso(r["started_at"]), finished_at=iso(r["finished_at"]),
        message=r["message"], deduplicated=deduplicated, result_dir=result["dir"] if result else None)


def _unprocessable(detail: str, field: str | None) -> JSONResponse:
    return JSONResponse(status_code=422, content={"detail": detail, "field": field})


@router.post("/bakes", status_code=201, response_model=BakePublic,
             responses={200: {"model": BakePublic, "description": "identical inputs were baked or are baking: "
                                                                  "that bake"},
                        401: {"model": Problem}, 403: {"model": Problem},
                        422: {"model": Problem, "description": "bad zone input, or more jobs than max_jobs_per_bake "
                                                               "(field names the zone file's bake.tile_size)"},
                        507: {"model": Problem, "description": "the store is full or read-only: retry later"}})
async def create_bake(body: BakeCreate, st: State, caller: SubmitAuth):
    files = [f.model_dump() for f in body.files]
    tod = body.tod if body.product == "irradiance" else None

    def prepare():
        zone_dir = materialise(st.store, st.settings.zones_path, body.zone, files)
        # bounded: the job count is checked by arithmetic before planning builds the list
        zone, lighting, jobs = plan_bake(zone_dir, tod, body.product, body.quality, body.samples,
                                         max_jobs=st.settings.max_jobs_per_bake)
        docs = [to_protocol(j, zone, lighting) for j in jobs]
        return docs, bake_key(zone, lighting, body.product, body.quality, body.samples, jobs)

    try:
        docs, key = await run_in_threadpool(prepare)
    except ZoneInputError as e:
        return _unprocessable(str(e), e.field)
    except AssetError as e:
        return _unprocessable(str(e), f"files[{e.path}]" + (f".{e.field}" if e.field else ""))
    except ValueError as e:
        return _unprocessable(str(e), None)
    if not body.force:
        existing = await off_loop(st, st.farm.find_bake, key)
        if existing is not None:
            row = await off_loop(st, st.farm.bake, existing["id"])
            return JSONResponse(status_code=200, content=bake_public(row, deduplicated=True).model_dump())

    def create():
        bake_id = st.farm.create_bake(zone=body.zone, tod=tod, product=body.product, quality=body.quality,
                                      source=body.source, source_ref=body.source_ref, priority=body.priority,
                                      samples=body.samples, jobs=docs, key=key, inputs=files)
        # a resubmit of a bake whose jobs were done (it failed, or was cancelled, later): the
        # same key means the same job documents, so their results are the same bytes
        # (``force`` asks for a bake from scratch)
        if body.force:
            return bake_id, 0
        earlier = {name: r for name, r in st.farm.done_results(key).items() if st.store.has(r[0])}
        reused = st.farm.adopt_results(bake_id, earlier) if earlier else 0
        return bake_id, reused

    try:
        bake_id, reused = await off_loop(st, create)
    except FarmError as e:
        raise http_error(e) from None
    log.info("bake queued", extra={"event": "bake_queued", "bake_id": bake_id, "zone": body.zone, "tod": tod,
                                   "product": body.product, "source": body.source, "jobs": len(docs),
                                   "reused": reused})
    if reused and st.assembler is not None:
        st.assembler.kick()
    return bake_public(await off_loop(st, st.farm.bake, bake_id))


@router.get("/bakes", response_model=list[BakePublic])
async def list_bakes(st: State, limit: Annotated[int, Query(ge=1, le=1000)] = 200,
                     state: Annotated[list[str] | None, Query(description="only bakes in these states")] = None):
    rows = await off_loop(st, st.farm.list_bakes, limit, state)
    return [bake_public(r) for r in rows]


@router.get("/bakes/{bake_id}", response_model=BakeDetail, responses={404: {"model": Problem}})
async def get_bake(bake_id: BakeId, st: State):
    def read():
        return st.farm.bake(bake_id), st.farm.jobs(bake_id), st.farm.attempts(bake_id)

    try:
        row, jobs, attempts = await off_loop(st, read)
    except FarmError as e:
        raise http_error(e) from None
    names = {j["id"]: j["name"] for j in jobs}
    result = json.loads(row["result"]) if row.get("result") else {}
    base = bake_public(row).model_dump()
    return BakeDetail(
        **base,
        jobs_detail=[JobPublic(job_id=j["name"], product=j["product"], level=j["level"], width=j["tile_w"],
                               height=j["tile_h"], state=j["state"], leases=j["leases"], failures=j["failures"],
                               worker_id=j["worker_id"], done=j["progress_done"], total=j["progress_total"],
                               result_sha256=j["result_sha256"], seconds=j["seconds"], message=j["message"])
                     for j in jobs],
        attempts=[AttemptPublic(lease_id=a["lease_id"], job_id=names.get(a["job_id"], str(a["job_id"])),
                                worker_id=a["worker_id"], started_at=iso(a["started_at"]), ended_at=iso(a["ended_at"]),
                                outcome=a["outcome"], message=a["message"]) for a in attempts],
        outputs=[Output(**o) for o in result.get("outputs", [])])


@router.post("/bakes/{bake_id}/cancel", response_model=BakePublic,
             responses={401: {"model": Problem}, 403: {"model": Problem}, 404: {"model": Problem},
                        409: {"model": Problem}})
async def cancel_bake(bake_id: BakeId, st: State, caller: SubmitAuth):
    try:
        row = await off_loop(st, st.farm.cancel_bake, bake_id)
    except FarmError as e:
        raise http_error(e) from None
    log.info("bake cancelled", extra={"event": "bake_cancelled", "bake_id": bake_id})
    return bake_public(row)
