"""``GET /health``: 200 when the database answers a query and the store takes a write, else
503 naming which one failed (``field``: ``database`` or ``store``).  The store probe writes
and deletes a small object; its answer is reused for ``health_probe_s`` seconds so that a
monitor polling /health does not turn into a stream of writes.  Both run off the event loop."""

from __future__ import annotations

import threading
import time

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import text

from bakefarm import __version__
from bakefarm.store import StoreUnavailable

from ..deps import State
from ..schemas import Health
from .common import API, STORE_RETRY_AFTER_S, errors, problem

router = APIRouter(prefix=API, tags=["health"])
_probe_lock = threading.Lock()


def _check_database(st) -> str | None:
    try:
        with st.farm.engine.connect() as conn:
            conn.execute(text("SELECT 1")).scalar()
    except Exception as e:
        return f"database does not answer: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
    return None


def _check_store(st) -> str | None:
    """The store probe's verdict, cached on the state for ``health_probe_s``."""
    with _probe_lock:
        now = time.monotonic()
        cached = getattr(st, "_store_probe", None)
        if cached is not None and now - cached[0] < st.settings.health_probe_s:
            return cached[1]
        try:
            st.store.probe()
            verdict = None
        except StoreUnavailable as e:
            verdict = str(e)
        except Exception as e:
            verdict = f"store probe failed: {type(e).__name__}: {e}"
        st._store_probe = (time.monotonic(), verdict)
        return verdict


@router.get("/health", response_model=Health, operation_id="health", responses=errors(503))
async def health(st: State):
    why = await run_in_threadpool(_check_database, st)
    if why is not None:
        return problem(503, why, "database", {"Retry-After": str(STORE_RETRY_AFTER_S)})
    why = await run_in_threadpool(_check_store, st)
    if why is not None:
        return problem(503, why, "store", {"Retry-After": str(STORE_RETRY_AFTER_S)})
    url = st.farm.engine.url
    return Health(status="ok", version=__version__, database=url.get_backend_name(), store=type(st.store).__name__,
                  schema_revision=st.revision)
