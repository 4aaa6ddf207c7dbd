"""The zone viewer's data: ``GET /api/v1/bakes/{bake_id}/texture``, a done bake's texture (the
assembled irradiance, AO or height EXR) as JSON: the zone's bounds, the level heights, and each
level's texels as base64 float32 (little-endian, row-major, row 0 at z0, column 0 at x0, the
channels interleaved).  The dashboard samples it with the math of ``bakefarm.sampler`` and
engine/ (web/src/sampler.ts), so a probe reads what ``bakefarm sample`` reads."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Annotated

import numpy as np
from fastapi import APIRouter, HTTPException
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from bakefarm.queue.machine import FarmError
from bakefarm.states import BakeState
from bakefarm.zones.limits import GEOMETRY_EXTENSIONS

from .deps import State
from .events import ViewAuth
from .routers.common import API, errors, http_error, off_loop

__all__ = ["router"]

TEXTURE_FILES = {"irradiance": "irradiance.exr", "ao": "ao.exr", "height": "height.exr"}

router = APIRouter(prefix=API, tags=["viewer"])


class Bounds(BaseModel):
    model_config = ConfigDict(extra="forbid")
    x0: float
    z0: float
    x1: float
    z1: float


class TextureLevel(BaseModel):
    model_config = ConfigDict(extra="forbid")
    level: int
    size: int = Field(description="texels a side")
    data: str = Field(description="base64 of size * size * len(channels) float32, little-endian, row-major "
                                  "(row 0 at z0, column 0 at x0), channels interleaved")


class TextureData(BaseModel):
    model_config = ConfigDict(extra="forbid")
    bake_id: str
    zone: str
    product: str
    tod: str | None
    channels: list[str]
    bounds: Bounds
    heights: list[float] = Field(description="h_k of level k (m); lod is piecewise linear in y between them")
    levels: list[TextureLevel]


def _read(path: Path) -> tuple[list[np.ndarray], dict, list[str], list[float]]:
    from bakefarm.sampler import ZoneTexture

    t = ZoneTexture.open(path)
    return t.levels, t.description, t.channels, t.heights


@router.get("/bakes/{bake_id}/texture", response_model=TextureData, operation_id="getBakeTexture",
            responses=errors(401, 403, 404, 422, e404="no such bake, or it has no assembled texture (not done)",
                             e403="the workers' registration token (it only registers)"))
async def bake_texture(bake_id: Annotated[str, PathParam(pattern=r"^[0-9a-f]{32}$")], st: State,
                       _: ViewAuth) -> TextureData:
    """A done bake's texture, every level (the zone viewer: docs/dashboard.md)."""
    try:
        row = await off_loop(st, st.farm.bake, bake_id)
    except FarmError as e:
        raise http_error(e) from None
    result = json.loads(row["result"]) if row.get("result") else None
    name = TEXTURE_FILES.get(row["product"])
    path = Path(result["dir"]) / name if result and name else None
    if row["state"] != BakeState.DONE or path is None or not path.is_file():
        raise HTTPException(404, detail=f"bake {bake_id} has no assembled texture ({row['state']})")
    levels, d, channels, heights = await run_in_threadpool(_read, path)
    b = d["bounds"]
    return TextureData(bake_id=bake_id, zone=row["zone"], product=row["product"], tod=row["tod"], channels=channels,
                       bounds=Bounds(x0=b["x0"], z0=b["z0"], x1=b["x1"], z1=b["z1"]), heights=heights,
                       levels=[TextureLevel(level=k, size=int(lv.shape[0]),
                                            data=base64.b64encode(np.ascontiguousarray(lv, "<f4").tobytes()).decode())
                               for k, lv in enumerate(levels)])


class GeometryFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    path: str = Field(description="relative to the zone's folder, as the bake's inputs name it")
    sha256: str = Field(description="the file in the blob store: GET /api/v1/blobs/{sha256}")


class ZoneGeometry(BaseModel):
    model_config = ConfigDict(extra="forbid")
    bake_id: str
    zone: str
    meshes: list[GeometryFile] = Field(description="the zone's geometry (glTF, GLB or OBJ), as the bake baked it")
    files: list[GeometryFile] = Field(description="every input of the bake (a glTF's buffers and images resolve "
                                                  "against these paths)")


@router.get("/bakes/{bake_id}/geometry", response_model=ZoneGeometry, operation_id="getBakeGeometry",
            responses=errors(401, 403, 404, 422, e404="no such bake",
                             e403="the workers' registration token (it only registers)"))
async def bake_geometry(bake_id: Annotated[str, PathParam(pattern=r"^[0-9a-f]{32}$")], st: State,
                        _: ViewAuth) -> ZoneGeometry:
    """The zone geometry a bake baked: its mesh files in the blob store (the zone viewer's 3D view)."""
    try:
        row = await off_loop(st, st.farm.bake_row, bake_id)
    except FarmError as e:
        raise http_error(e) from None
    files = [GeometryFile(path=f["path"], sha256=f["sha256"]) for f in json.loads(row.get("inputs") or "[]")
             if isinstance(f, dict) and "path" in f and "sha256" in f]
    ext = GEOMETRY_EXTENSIONS
    return ZoneGeometry(bake_id=bake_id, zone=row["zone"], meshes=[f for f in files if f.path.lower().endswith(ext)],
                        files=files)
