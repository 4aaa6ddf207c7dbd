"""The asset-repository watcher: push webhooks (GitHub, Gitea, GitLab) and its status.

``POST /api/v1/vcs/webhook`` takes no bearer token: each provider's own signature is the
credential (bakefarm.vcs.webhooks).  Unsigned or wrongly signed -> 401 and nothing happens; a
verified push for the watched repository and branch triggers an immediate fetch; a verified
push for another repository or branch is answered 200 ``{"triggered": false}`` and logged.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse

from bakefarm.vcs.webhooks import WebhookRefused, matches, parse_push, verify

from ..logs import log
from .common import API

router = APIRouter(prefix=API + "/vcs", tags=["vcs"])
MAX_HOOK_BYTES = 25 << 20  # GitHub caps payloads at 25 MB


def _watcher(request: Request):
    w = getattr(request.app.state, "vcs", None)
    if w is None:
        raise HTTPException(404, detail="this scheduler watches no asset repository (set BAKEFARM_VCS_REPO)")
    return w


@router.post("/webhook", responses={401: {"description": "missing or wrong signature / token"},
                                    404: {"description": "no repository is watched"},
                                    413: {"description": "payload too large"},
                                    422: {"description": "verified, but not the provider's JSON"}})
async def webhook(request: Request):
    w = _watcher(request)
    body = await request.body()
    if len(body) > MAX_HOOK_BYTES:
        raise HTTPException(413, detail=f"payload larger than {MAX_HOOK_BYTES} bytes")
    try:
        provider = verify(request.headers, body, w.config)
    except WebhookRefused as e:
        log.warning(f"webhook refused: {e}", extra={"event": "vcs_webhook_refused", "detail": str(e),
                                                    "url": request.client.host if request.client else None})
        return JSONResponse(status_code=401, content={"detail": str(e), "field": None})
    try:
        ev = parse_push(provider, request.headers, body)
    except ValueError as e:
        return JSONResponse(status_code=422, content={"detail": f"{provider} webhook: {e}", "field": "body"})
    ok, why = matches(ev, w.config)
    if not ok:
        log.info(f"{provider} webhook ignored: {why}", extra={"event": "vcs_webhook_ignored", "detail": why})
        return {"triggered": False, "provider": provider, "ignored": why}
    w.trigger(f"{provider} push to {ev.branch} ({(ev.after or '')[:12]})")
    return {"triggered": True, "provider": provider, "after": ev.after}


@router.get("/status")
async def status(request: Request):
    """The watcher's state: last processed commit, bakes in flight, recent check-ins and failures."""
    w = _watcher(request)
    snap = await run_in_threadpool(w.snapshot)
    c = w.config
    return {"repo": c.repo if not c.is_url else c.repo.split("@")[-1], "branch": c.branch,
            "last_commit": snap.get("last_commit"), "fetches": snap.get("fetches", 0),
            "products": snap.get("products", {}), "groups": snap.get("groups", {}),
            "checkins": snap.get("checkins", [])[-20:], "failures": snap.get("failures", [])[-20:],
            "events": snap.get("events", [])[-50:]}
