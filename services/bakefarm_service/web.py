"""The dashboard (web/, built into web/dist by ``make setup``) served at ``/``: the scheduler
needs no Node to run it.  Without a build, ``/`` says how to make one.  The pages hold no
token: the dashboard asks for one and keeps it in the tab's sessionStorage (docs/dashboard.md).
"""

from __future__ import annotations

import os
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

__all__ = ["install_web", "WEB_DIST"]

#: the checkout's build (``services`` is installed editable); BAKEFARM_WEB_DIST points elsewhere
WEB_DIST = Path(os.environ.get("BAKEFARM_WEB_DIST") or Path(__file__).resolve().parents[2] / "web" / "dist")

#: same-origin only: scripts, styles and API calls from the scheduler itself, nothing inline
HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; style-src 'self' 'unsafe-inline'; "
                               "object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "Cache-Control": "no-cache",
}

NOT_BUILT = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>bakefarm: dashboard not built</title></head>
<body><main><h1>The bakefarm dashboard is not built</h1>
<p>The scheduler serves the dashboard from <code>{dist}</code>, which does not hold a build.
Build it once with <code>make setup</code> in the bakefarm checkout
(or <code>cd web &amp;&amp; npm ci &amp;&amp; npm run build</code>), then reload this page.</p>
<p>The API answers meanwhile: <a href="/docs">/docs</a>, <a href="/api/v1/health">/api/v1/health</a>.</p>
</main></body></html>
"""


def install_web(app: FastAPI, dist: Path | None = None) -> None:
    dist = Path(dist or WEB_DIST)
    app.mount("/assets", StaticFiles(directory=dist / "assets", check_dir=False), name="dashboard-assets")

    @app.get("/", include_in_schema=False)
    async def dashboard():
        index = dist / "index.html"
        if not index.is_file():
            return HTMLResponse(NOT_BUILT.format(dist=dist), status_code=503, headers=HEADERS)
        return FileResponse(index, media_type="text/html", headers=HEADERS)
