"""Bakes: submit (zone inputs by hash), list, detail, cancel."""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, Path, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from bakefarm.farm.submit import BakeSpec, ZoneInputError, enqueue, prepare
from bakefarm.farm.tiling import fleet_of
from bakefarm.queue.machine import FarmError
from bakefarm.states import BakeState, JobState
from bakefarm.zones import AssetError

from ..deps import ARTIST_SCOPE, Caller, State, SubmitAuth
from ..logs import log
from ..schemas import AttemptPublic, BakeCreate, BakeDetail, BakePublic, JobPublic, Output, Progress
from ..state import iso
from .common import API, errors, http_error, off_loop, problem

router = APIRouter(prefix=API, tags=["bakes"])
BakeId = Annotated[str, Path(pattern=r"^[0-9a-f]{32}$")]


def bake_public(r: dict, *, deduplicated: bool = False) -> BakePublic:
    p = r.get("progress") or {}
    total = p.get("rows_total") or 0
    frac = (p.get("rows_done", 0.0) / total) if total else 0.0
    if r["state"] in (BakeState.ASSEMBLING, BakeState.DONE):
        frac = 1.0
    result = json.loads(r["result"]) if r.get("result") else None
    return BakePublic(
        bake_id=r["id"], zone=r["zone"], tod=r["tod"], product=r["product"], quality=r["quality"],
        samples=r["samples"], source=r["source"], source_ref=r["source_ref"], priority=r["priority"],
        state=r["state"], jobs=r["job_count"],
        progress=Progress(**{k.value: p.get(k, 0) for k in JobState},
                          fraction=round(min(1.0, frac), 6)),
        created_at=iso(r["created_at"]), started_at=iso(r["started_at"]), finished_at=iso(r["finished_at"]),
        message=r["message"], deduplicated=deduplicated, result_dir=result["dir"] if result else None,
        submitted_by=r.get("submitted_by"), region=json.loads(r["region"]) if r.get("region") else None,
        base_commit=r.get("base_commit"))


def _unprocessable(detail: str, field: str | None) -> Response:
    return problem(422, detail, field)


def _outside_artist_scope(body: BakeCreate, caller: Caller, st) -> Response | None:
    """An artist token submits artist bakes at no more than the farm's artist priority: the
    farm shares its workers between artists equally (bakefarm.queue.leases), which a commit
    source or a higher weight would get around.  403 naming the field; None when allowed."""
    if caller.kind != "artist":
        return None
    if body.source != "artist":
        return problem(403, f"{ARTIST_SCOPE}: its bakes are artist bakes (source artist); commit bakes come "
                            "from the repository watcher or the shared submit token", "source")
    top = st.settings.artist_priority
    if body.priority is not None and body.priority > top:
        return problem(403, f"{ARTIST_SCOPE}, at a priority of at most {top} (the farm shares its workers "
                            f"equally between artists), not {body.priority}", "priority")
    return None


@router.post("/bakes", status_code=201, response_model=BakePublic, operation_id="createBake",
             responses={200: {"model": BakePublic, "description": "identical inputs were baked or are baking: "
                                                                  "that bake"},
                        **errors(400, 401, 403, 422, 507,
                                 e403="not a submit or artist token, or an artist token asking for source commit "
                                      "or a priority above the farm's artist priority (field names it)",
                                 e422="bad zone input, or more jobs than max_jobs_per_bake (field names the zone "
                                      "file's bake.tile_size), or the request does not match the schema")})
async def create_bake(body: BakeCreate, st: State, caller: SubmitAuth, response: Response,
                      request: Request) -> BakePublic | Response:
    if (refused := _outside_artist_scope(body, caller, st)) is not None:
        return refused
    spec = BakeSpec(zone=body.zone, product=body.product, files=[f.model_dump() for f in body.files], tod=body.tod,
                    quality=body.quality, samples=body.samples, source=body.source, source_ref=body.source_ref,
                    priority=body.priority, force=body.force,
                    region=tuple(body.region) if body.region is not None else None, base_commit=body.base_commit,
                    submitted_by=caller.artist)
    # a region bake composites onto a commit of the repository the farm watches (None: none)
    watcher = getattr(request.app.state, "vcs", None)
    try:
        # the tile size is chosen for the workers online now (bakefarm.farm.tiling)
        fleet = await off_loop(st, fleet_of, st.farm) if spec.region is None else None
        # bounded: the job count is checked by arithmetic before planning builds the list
        prepared = await run_in_threadpool(prepare, st.store, st.settings.zones_path, spec,
                                           st.settings.max_jobs_per_bake,
                                           repo=watcher.repo if watcher is not None else None, fleet=fleet)
    except ZoneInputError as e:
        return _unprocessable(str(e), e.field)
    except AssetError as e:
        return _unprocessable(str(e), f"files[{e.path}]" + (f".{e.field}" if e.field else ""))
    except ValueError as e:
        return _unprocessable(str(e), None)
    try:  # dedupe by the inputs key, create, adopt earlier results (bakefarm.farm.submit)
        sub = await off_loop(st, enqueue, st.farm, st.store, prepared)
    except FarmError as e:
        raise http_error(e) from None
    row = await off_loop(st, st.farm.bake, sub.bake_id)
    if sub.deduplicated:
        response.status_code = 200
        return bake_public(row, deduplicated=True)
    log.info("bake queued", extra={"event": "bake_queued", "bake_id": sub.bake_id, "zone": body.zone,
                                   "tod": spec.time_of_day, "product": body.product, "source": body.source,
                                   "jobs": sub.jobs, "reused": sub.reused})
    if sub.reused and st.assembler is not None:
        st.assembler.kick()
    return bake_public(row)


@router.get("/bakes", response_model=list[BakePublic], operation_id="listBakes", responses=errors(422))
async def list_bakes(st: State, limit: Annotated[int, Query(ge=1, le=1000)] = 200,
                     state: Annotated[list[str] | None, Query(description="only bakes in these states")] = None):
    rows = await off_loop(st, st.farm.list_bakes, limit, state)
    return [bake_public(r) for r in rows]


@router.get("/bakes/{bake_id}", response_model=BakeDetail, operation_id="getBake", responses=errors(404, 422))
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


@router.post("/bakes/{bake_id}/cancel", response_model=BakePublic, operation_id="cancelBake",
             responses=errors(401, 403, 404, 409, 422, e409="the bake is already done, failed or cancelled",
                              e403="not a submit or artist token, or an artist token and a bake its artist did "
                                   "not submit"))
async def cancel_bake(bake_id: BakeId, st: State, caller: SubmitAuth):
    try:
        # an artist token may cancel only its own bakes: the queue checks it in the same transaction
        row = await off_loop(st, st.farm.cancel_bake, bake_id, artist=caller.artist)  # None but for artist tokens
    except FarmError as e:
        raise http_error(e) from None
    log.info("bake cancelled", extra={"event": "bake_cancelled", "bake_id": bake_id})
    return bake_public(row)
