from __future__ import annotations

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import PlainTextResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from ..deps import State

router = APIRouter(tags=["metrics"])


@router.get("/metrics", response_class=PlainTextResponse, operation_id="metrics",
            responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format"}})
async def metrics(st: State) -> PlainTextResponse:
    body = await run_in_threadpool(generate_latest, st.metrics.registry)
    return PlainTextResponse(body, media_type=CONTENT_TYPE_LATEST)
