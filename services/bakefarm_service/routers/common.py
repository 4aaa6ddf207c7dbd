from __future__ import annotations

from fastapi import HTTPException

from bakefarm.queue.machine import FarmError

API = "/api/v1"
LEASE_ID = r"^[0-9a-f]{32}$"
WORKER_ID = r"^[0-9a-f]{32}$"
SHA256 = r"^[0-9a-f]{64}$"

PROBLEMS = {code: {"model": None, "description": d} for code, d in (
    (401, "missing or unknown credentials"),
    (403, "credentials of the wrong kind"),
)}


def http_error(e: FarmError) -> HTTPException:
    return HTTPException(e.status, detail=str(e), headers={"X-Error-Field": e.field} if e.field else None)
