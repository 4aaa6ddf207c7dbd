"""The asset-repository watcher: push webhooks (GitHub, Gitea, GitLab) and its status.

``POST /api/v1/vcs/webhook`` takes no bearer token: each provider's own signature is the
credential (bakefarm.vcs.webhooks).  Unsigned or wrongly signed -> 401 and nothing happens; a
verified push for the watched repository and branch triggers an immediate fetch; a verified
push for another repository or branch is answered 200 ``{"triggered": false}`` and logged.

The body is never held before it is checked: what the headers alone can refuse (no provider,
provider not configured, no signature header, wrong GitLab token) is refused with 401 before a
byte of the body is read; a ``Content-Length`` over the limit is 413 at once; the body is then
read as a stream and refused with 413 as soon as it passes the limit.  A verified delivery whose
id (``X-GitHub-Delivery``, ``X-Gitea-Delivery``, ``X-Gitlab-Event-UUID``) was seen before is
answered 200 ``{"triggered": false, "ignored": "duplicate delivery <id>"}`` and fetches nothing.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, Response
from fastapi.concurrency import run_in_threadpool

from bakefarm.vcs.webhooks import WebhookRefused, delivery_id, matches, parse_push, precheck, verify

from ..logs import log
from ..schemas import VcsStatus, WebhookPublic
from .common import API, errors, problem

router = APIRouter(prefix=API + "/vcs", tags=["vcs"])
MAX_HOOK_BYTES = 25 << 20  # GitHub caps payloads at 25 MB


def _watcher(request: Request):
    w = getattr(request.app.state, "vcs", None)
    if w is None:
        raise HTTPException(404, detail="this scheduler watches no asset repository (set BAKEFARM_VCS_REPO)")
    return w


@router.post("/webhook", response_model=WebhookPublic, response_model_exclude_unset=True, operation_id="vcsWebhook",
             responses=errors(401, 404, 413, 422, e401="missing or wrong signature / token",
                              e404="no repository is watched", e413="payload too large",
                              e422="verified, but not the provider's JSON"))
async def webhook(request: Request) -> WebhookPublic | Response:
    w = _watcher(request)
    declared = request.headers.get("content-length")
    if declared is not None and (not declared.strip().isdigit() or int(declared) > MAX_HOOK_BYTES):
        return _too_large(f"Content-Length {declared[:40]}")
    try:
        precheck(request.headers, w.config)  # refuse what the headers alone refuse, body unread
    except WebhookRefused as e:
        return _refused(request, e)
    body = await _bounded_body(request)
    if body is None:
        return _too_large("the body")
    try:
        provider = verify(request.headers, body, w.config)
    except WebhookRefused as e:
        return _refused(request, e)
    delivery = delivery_id(provider, request.headers)
    if delivery is not None and not w.first_delivery(provider, delivery):
        why = f"duplicate delivery {delivery}"
        log.info(f"{provider} webhook ignored: {why}", extra={"event": "vcs_webhook_duplicate", "detail": why})
        return WebhookPublic(triggered=False, provider=provider, ignored=why)
    try:
        ev = parse_push(provider, request.headers, body)
    except ValueError as e:
        return problem(422, f"{provider} webhook: {e}", "body")
    ok, why = matches(ev, w.config)
    if not ok:
        log.info(f"{provider} webhook ignored: {why}", extra={"event": "vcs_webhook_ignored", "detail": why})
        return WebhookPublic(triggered=False, provider=provider, ignored=why)
    w.trigger(f"{provider} push to {ev.branch} ({(ev.after or '')[:12]})")
    return WebhookPublic(triggered=True, provider=provider, after=ev.after)


def _refused(request: Request, e: WebhookRefused) -> Response:
    log.warning(f"webhook refused: {e}", extra={"event": "vcs_webhook_refused", "detail": str(e),
                                                "url": request.client.host if request.client else None})
    return problem(401, str(e))


def _too_large(what: str) -> Response:
    # the connection is closed: the rest of the body is never read
    return problem(413, f"webhook payload too large: {what} is over {MAX_HOOK_BYTES} bytes", "body",
                   {"Connection": "close"})


async def _bounded_body(request: Request) -> bytes | None:
    """The body, read as a stream; None as soon as it passes MAX_HOOK_BYTES."""
    body = bytearray()
    async for chunk in request.stream():
        if len(body) + len(chunk) > MAX_HOOK_BYTES:
            return None
        body += chunk
    return bytes(body)


@router.get("/status", response_model=VcsStatus, operation_id="vcsStatus",
            responses=errors(404, e404="no repository is watched"))
async def status(request: Request) -> VcsStatus:
    """The watcher's state: last processed commit, bakes in flight, recent check-ins and failures."""
    w = _watcher(request)
    snap = await run_in_threadpool(w.snapshot)
    c = w.config
    return VcsStatus(repo=c.display_repo, branch=c.branch,
                     last_commit=snap.get("last_commit"), fetches=snap.get("fetches", 0),
                     products=snap.get("products", {}), groups=snap.get("groups", {}),
                     checkins=snap.get("checkins", [])[-20:], failures=snap.get("failures", [])[-20:],
                     events=snap.get("events", [])[-50:])
