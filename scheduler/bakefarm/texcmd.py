"""Commands for zone textures (registered through ``bakefarm.cli.COMMAND_MODULES``)::

    bakefarm assemble SLICES_DIR --out DIR [--products LIST] [--ktx2] [--no-previews]
    bakefarm sample TEXTURE x y z
    bakefarm sample TEXTURE --points FILE
    bakefarm export-ktx2 TEXTURE.exr --out FILE.ktx2
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

__all__ = ["register"]


def register(sub) -> None:
    from .cli import _products

    a = sub.add_parser("assemble", help="assemble level slices into irradiance.exr, ao.exr, height.exr")
    a.add_argument("slices_dir", metavar="SLICES_DIR", type=Path,
                   help="a bake folder (slices/ + manifest.json) or its slices/ folder")
    a.add_argument("--out", metavar="DIR", type=Path, required=True)
    a.add_argument("--products", type=_products, default=None, metavar="LIST",
                   help="comma-separated subset of irradiance,ao,height (default: every product found)")
    a.add_argument("--ktx2", action="store_true", help="also export irradiance.ktx2 and ao.ktx2")
    a.add_argument("--no-previews", action="store_true", help="no contact sheets / cross-section")
    a.set_defaults(run=_cmd_assemble)

    s = sub.add_parser("sample", help="look up a zone texture at world positions (the runtime sampler)")
    s.add_argument("texture", metavar="TEXTURE", type=Path)
    s.add_argument("xyz", metavar="X Y Z", nargs="*", type=float, help="one world position (metres)")
    s.add_argument("--points", metavar="FILE", type=Path, help="one 'x y z' a line")
    s.set_defaults(run=_cmd_sample)

    k = sub.add_parser("export-ktx2", help="write a zone texture as KTX2 (RGBA16F / R16F, all mip levels)")
    k.add_argument("texture", metavar="TEXTURE", type=Path)
    k.add_argument("--out", metavar="FILE", type=Path, required=True)
    k.set_defaults(run=_cmd_ktx2)


def _error(message: str):
    from .cli_errors import UsageError

    return UsageError(message)


def _cmd_assemble(args) -> int:
    from .texture import TextureError, assemble

    try:
        res = assemble(args.slices_dir, args.out, products=args.products, ktx2=args.ktx2,
                       previews=not args.no_previews)
    except TextureError as e:
        raise _error(f"assemble: {e}") from None
    for product, p in res.textures.items():
        d = res.descriptions[product]
        print(f"{product}: {p} ({d['num_levels']} level{'s' if d['num_levels'] != 1 else ''}, "
              f"{p.stat().st_size} bytes)")
    for p in res.ktx2.values():
        print(f"ktx2: {p} ({p.stat().st_size} bytes)")
    for p in res.previews:
        print(f"preview: {p}")
    if res.manifest:
        print(f"manifest: {res.manifest}")
    return 0


def _fmt(x: float) -> str:
    return f"{x:.6g}" if math.isfinite(x) else str(x)


def _cmd_sample(args) -> int:
    import numpy as np

    from .sampler import ZoneTexture, load_points
    from .texture import TextureError

    if args.points is None and len(args.xyz) != 3:
        raise _error("sample: give X Y Z (three numbers) or --points FILE")
    if args.points is not None and args.xyz:
        raise _error("sample: give either X Y Z or --points FILE, not both")
    try:
        tex = ZoneTexture.open(args.texture)
    except TextureError as e:
        raise _error(f"sample: {e}") from None
    if args.points is not None:
        try:
            pts = load_points(args.points)
        except ValueError as e:
            raise _error(f"sample: {e}") from None
    else:
        pts = np.asarray([args.xyz], np.float64)
    vals, lods = tex.sample(pts)
    names = tex.channels
    if args.points is None:
        v = vals[0]
        parts = " ".join(f"{n}={_fmt(float(x))}" for n, x in zip(names, v, strict=False))
        print(f"{parts} lod={float(lods[0]):.6g}")
        return 0
    out = [f"# x y z {' '.join(names)} lod"]
    for p, v, lod in zip(pts, vals, lods, strict=True):
        out.append(" ".join(_fmt(float(x)) for x in (*p, *v, lod)))
    sys.stdout.write("\n".join(out) + "\n")
    return 0


def _cmd_ktx2(args) -> int:
    from .texture import TextureError, export_ktx2

    try:
        p = export_ktx2(args.texture, args.out)
    except TextureError as e:
        raise _error(f"export-ktx2: {e}") from None
    print(f"{p} ({p.stat().st_size} bytes)")
    return 0
