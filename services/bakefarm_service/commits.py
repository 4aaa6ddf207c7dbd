"""One commit of the watched repository for the dashboard's Commits page:
``GET /api/v1/vcs/commits/{sha}`` -- its summary, author, time and trailers (a check-in's
``Bakefarm-Source-Commit`` and inputs trailers, docs/vcs.md).  Read from the watcher's own
repository (``bakefarm.vcs.AssetRepo``, thread-safe)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from bakefarm.vcs.repo import RepoError, parse_trailers

from .events import ViewAuth
from .routers.common import API, errors

__all__ = ["router"]

router = APIRouter(prefix=API + "/vcs", tags=["vcs"])


class Trailer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    key: str
    value: str


class CommitInfo(BaseModel):
    model_config = ConfigDict(extra="forbid")
    commit: str
    summary: str = Field(description="the first line of the message")
    author: str
    committed_at: str
    parents: list[str]
    trailers: list[Trailer] = Field(description="the message's trailer block, in order")


@router.get("/commits/{sha}", response_model=CommitInfo, operation_id="vcsCommit",
            responses=errors(401, 403, 404, 422, e404="no repository is watched, or it has no such commit",
                             e403="the workers' registration token (it only registers)"))
async def vcs_commit(sha: Annotated[str, PathParam(pattern=r"^[0-9a-f]{40}$")], request: Request,
                     _: ViewAuth) -> CommitInfo:
    """A commit of the watched repository with its trailers (the dashboard's Commits page)."""
    w = getattr(request.app.state, "vcs", None)
    if w is None:
        raise HTTPException(404, detail="this scheduler watches no asset repository (set BAKEFARM_VCS_REPO)")

    def read() -> CommitInfo:
        try:
            c = w.repo.commit(sha)
        except RepoError as e:
            raise HTTPException(404, detail=str(e)) from None
        msg = c.message
        return CommitInfo(commit=str(c.id), summary=msg.strip().splitlines()[0] if msg.strip() else "",
                          author=f"{c.author.name} <{c.author.email}>",
                          committed_at=datetime.fromtimestamp(c.commit_time, UTC).isoformat().replace("+00:00", "Z"),
                          parents=[str(p) for p in c.parent_ids],
                          trailers=[Trailer(key=k, value=v) for k, v in parse_trailers(msg)])

    return await run_in_threadpool(read)
