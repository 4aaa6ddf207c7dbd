"""The yardstick of ``bench farm``: an empty FastAPI route under the same uvicorn (uvloop,
httptools), so that the scheduler's CPU per cycle can be quoted in empty requests measured in
the same run -- a figure the machine's load changes far less than milliseconds.

    python -m uvicorn bakefarm_tools.bench.empty_app:app
"""

from __future__ import annotations

from fastapi import FastAPI

app = FastAPI()


@app.post("/empty")
async def empty() -> dict:
    return {}
