"""KTX2 export of a zone texture (docs/texture-format.md, "KTX2"): RGBA16F / R16F with every mip
level of the EXR, through the npm package ktx-parse (``bakefarm/ktx2/write_ktx2.mjs``)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .texture import TextureError, read_texture_levels

__all__ = ["ktx2_tool_dir", "export_ktx2"]


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")



def ktx2_tool_dir() -> Path:
    return Path(__file__).resolve().parent / "ktx2"


def export_ktx2(exr_path: Path | str, out_path: Path | str, *, node: str | None = None) -> Path:
    """Write the texture as KTX2 (RGBA16F, or R16F for ao; every mip level of the EXR) through
    the npm package ktx-parse (``bakefarm/ktx2/write_ktx2.mjs``).  Metadata goes into the
    key/value data: ``KTXorientation`` and ``bakefarm:description``."""
    exr_path, out_path = Path(exr_path), Path(out_path)
    levels, desc, names = read_texture_levels(exr_path, pixel_format=oiio.HALF)
    if desc["product"] == "height":
        raise TextureError(f"{exr_path}: the height map is not exported to KTX2")
    tool = ktx2_tool_dir()
    if not (tool / "node_modules" / "ktx-parse").is_dir():
        raise TextureError(f"{tool}: ktx-parse is not installed (run `make setup`, or "
                           f"`npm ci --prefix {tool}`)")
    node = node or shutil.which("node")
    if not node:
        raise TextureError("node is not on PATH (KTX2 export runs ktx-parse under Node.js)")
    chans = 4 if desc["product"] == "irradiance" else 1
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp(out_path)
    raw = tmp.with_suffix(".levels")
    with open(raw, "wb") as f:
        for lv in levels:
            f.write(np.ascontiguousarray(lv[:, :, :chans].astype(np.float16)).astype("<f2").tobytes())
    header = {
        "width": int(levels[0].shape[1]),
        "height": int(levels[0].shape[0]),
        "channels": chans,
        "levels": len(levels),
        "levels_file": str(raw),
        "out": str(tmp),
        "key_values": {"KTXorientation": "rd",
                       "bakefarm:description": json.dumps(desc, sort_keys=True, separators=(",", ":"))},
    }
    try:
        proc = subprocess.run([node, str(tool / "write_ktx2.mjs")], input=json.dumps(header),
                              capture_output=True, text=True, timeout=120)
        if proc.returncode != 0:
            raise TextureError(f"KTX2 export of {exr_path} failed: {proc.stderr.strip() or proc.stdout.strip()}")
        os.replace(tmp, out_path)
    finally:
        raw.unlink(missing_ok=True)
        tmp.unlink(missing_ok=True)
    return out_path
