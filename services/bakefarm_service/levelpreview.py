"""Each level's picture while its bake runs: ``GET /api/v1/bakes/{bake_id}/levels/{level}/preview``.

A PNG of the level as far as its jobs have landed: every done job's stored tile put at its place
(the job document's ``tile``), texels not landed yet transparent.  The dashboard's bake page
fetches it again when jobs of the level finish (the event stream), so the picture fills in as
the bake runs.  Each level's canvas is kept (the most recent 32 levels) and only the tiles that
landed since the last request are read from the store, so a refresh costs the new tiles, not
the level.  The raw tiles are not filled or stitched (that is assembly's job): this is a view of
the work, not the product.  Tone: irradiance as the zone viewer draws it (the brightest texel
landed so far is white, gamma 2.2), AO grey, height normalised over the texels hit.
"""

from __future__ import annotations

import json
import math
import tempfile
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Annotated

import numpy as np
from fastapi import APIRouter, HTTPException, Request, Response
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select

from bakefarm.queue.machine import FarmError
from bakefarm.queue.sql import J
from bakefarm.states import JobState

from .deps import State
from .events import ViewAuth
from .routers.common import API, errors, http_error

__all__ = ["router", "LevelPreviews"]

MAX_PX = 256  # the picture's pixels a side at most (one texel in every ceil(size / 256) a side)
KEEP = 32  # levels whose canvas is kept
_CHANNELS = {"irradiance": ("R", "G", "B"), "ao": ("Y",), "height": ("Y",)}
HEIGHT_NO_HIT = -10000.0


class _Level:
    def __init__(self, product: str, size: int):
        self.product = product
        self.size = size
        self.values = np.zeros((size, size, len(_CHANNELS[product])), np.float32)
        self.landed = np.zeros((size, size), bool)
        self.valid = np.zeros((size, size), np.float32)
        self.placed: dict[str, str] = {}  # job name -> the result placed
        self.png: bytes | None = None


class LevelPreviews:
    """The canvases of the recent levels (one lock: requests come from the thread pool)."""

    def __init__(self, farm, store):
        self.farm = farm
        self.store = store
        self.levels: OrderedDict[tuple[str, int], _Level] = OrderedDict()
        self.lock = threading.Lock()

    def render(self, bake_id: str, level: int) -> tuple[bytes, int, int]:
        """(png, jobs landed, jobs of the level); 404 when the level has no jobs."""
        row = self.farm.bake_row(bake_id)
        with self.farm.engine.connect() as conn:
            jobs = conn.execute(select(J.c.name, J.c.state, J.c.result_sha256).where(
                J.c.bake_id == bake_id, J.c.level == level)).all()
        if not jobs:
            raise HTTPException(404, detail=f"bake {bake_id} has no jobs at level {level}")
        done = {n: sha for n, state, sha in jobs if state == JobState.DONE and sha}
        with self.lock:
            lv = self.levels.pop((bake_id, level), None)
            try:
                lv = self._update(bake_id, level, row["product"], lv, done)
            finally:
                if lv is not None:
                    self.levels[(bake_id, level)] = lv
                    while len(self.levels) > KEEP:
                        self.levels.popitem(last=False)
            if lv.png is None:
                lv.png = _png(_tone(lv))
            return lv.png, len(lv.placed), len(jobs)

    def _update(self, bake_id: str, level: int, product: str, lv: _Level | None, done: dict[str, str]) -> _Level:
        new = [n for n, sha in done.items() if lv is None or lv.placed.get(n) != sha]
        docs = {}
        if new or lv is None:  # the documents of the new tiles (or of one job: the level's size)
            q = select(J.c.name, J.c.doc).where(J.c.bake_id == bake_id, J.c.level == level)
            q = q.where(J.c.name.in_(new)) if new else q.limit(1)
            with self.farm.engine.connect() as conn:
                docs = {n: json.loads(d) for n, d in conn.execute(q)}
        if lv is None:
            doc = next(iter(docs.values()))
            lv = _Level(product, max(1, int(doc["zone"]["resolution"]) >> level))
        if not new:
            return lv
        with tempfile.TemporaryDirectory(prefix="bakefarm-level-") as tmp:
            for name in new:
                self._place(lv, docs[name], done[name], Path(tmp) / "tile.exr")
                lv.placed[name] = done[name]
        lv.png = None
        return lv

    def _place(self, lv: _Level, doc: dict, sha: str, path: Path) -> None:
        from bakefarm.slices import read_exr

        self.store.get_file(sha, path)
        chans, _, (w, h) = read_exr(path)
        t = doc["tile"]
        x, y = int(t["x"]), int(t["y"])
        w, h = min(w, lv.size - x), min(h, lv.size - y)
        if w <= 0 or h <= 0:
            return
        for k, c in enumerate(_CHANNELS[lv.product]):
            lv.values[y:y + h, x:x + w, k] = chans[c][:h, :w]
        lv.valid[y:y + h, x:x + w] = chans["valid"][:h, :w] if "valid" in chans else 1.0
        lv.landed[y:y + h, x:x + w] = True


def _tone(lv: _Level) -> np.ndarray:
    """RGBA uint8, at most MAX_PX a side; not landed: transparent."""
    step = max(1, math.ceil(lv.size / MAX_PX))
    v = lv.values[::step, ::step]
    landed = lv.landed[::step, ::step]
    ok = landed & (lv.valid[::step, ::step] > 0) & np.isfinite(v).all(axis=2)
    out = np.zeros(v.shape[:2] + (3,), np.float64)
    if lv.product == "irradiance":
        top = float(v[ok].max()) if ok.any() else 0.0
        out = np.power(np.clip(np.where(ok[:, :, None], v, 0.0) / (top or 1.0), 0.0, 1.0), 1 / 2.2)
    elif lv.product == "ao":
        out = np.repeat(np.clip(np.where(ok, v[:, :, 0], 0.0), 0.0, 1.0)[:, :, None], 3, axis=2)
    else:
        y = v[:, :, 0]
        hit = ok & (y > HEIGHT_NO_HIT * 0.5)
        g = np.zeros(y.shape)
        if hit.any():
            lo, hi = float(y[hit].min()), float(y[hit].max())
            g[hit] = 1.0 if hi <= lo else 0.1 + 0.9 * (y[hit] - lo) / (hi - lo)
        out = np.repeat(g[:, :, None], 3, axis=2)
    rgba = np.zeros(v.shape[:2] + (4,), np.uint8)
    rgba[:, :, :3] = np.floor(out * 255.0 + 0.5).astype(np.uint8)
    rgba[:, :, 3] = np.where(landed, 255, 0)
    return rgba


def _png(rgba: np.ndarray) -> bytes:
    import OpenImageIO as oiio

    h, w, c = rgba.shape
    with tempfile.TemporaryDirectory(prefix="bakefarm-png-") as tmp:
        p = Path(tmp) / "level.png"
        out = oiio.ImageOutput.create(str(p))
        spec = oiio.ImageSpec(w, h, c, oiio.UINT8)
        if out is None or not out.open(str(p), spec):
            raise RuntimeError(f"cannot write a PNG: {oiio.geterror()}")
        out.write_image(np.ascontiguousarray(rgba))
        out.close()
        return p.read_bytes()


router = APIRouter(prefix=API, tags=["viewer"])


@router.get("/bakes/{bake_id}/levels/{level}/preview", operation_id="getLevelPreview",
            response_class=Response,
            responses={200: {"description": "the level as far as its jobs have landed (PNG, RGBA: not landed "
                                            "transparent); X-Bakefarm-Jobs-Landed: landed/jobs of the level",
                             "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}},
                       **errors(401, 403, 404, 422, e404="no such bake, or no jobs at that level",
                                e403="the workers' registration token (it only registers)")})
async def level_preview(bake_id: Annotated[str, PathParam(pattern=r"^[0-9a-f]{32}$")],
                        level: Annotated[int, PathParam(ge=0, le=30)], request: Request, st: State,
                        _: ViewAuth) -> Response:
    """A picture of one level of a bake from its landed tiles (the bake page: docs/dashboard.md)."""
    app = request.app.state
    if getattr(app, "level_previews", None) is None:
        app.level_previews = LevelPreviews(st.farm, st.store)
    try:  # not the database pool: reading tiles must not hold up the bake page's reads
        png, landed, total = await run_in_threadpool(app.level_previews.render, bake_id, level)
    except FarmError as e:
        raise http_error(e) from None
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-store",
                                                          "X-Bakefarm-Jobs-Landed": f"{landed}/{total}"})
