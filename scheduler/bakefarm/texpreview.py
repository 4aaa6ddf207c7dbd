"""Previews of assembled zone textures: a contact sheet of all levels and a vertical cross-section.

- ``<product>_contact.png``: every level k of the texture side by side at the zone's extent
  (north up, west left, axes in metres), one false-colour scale for all levels with its colour
  bar (irradiance: luminance of A on a log scale, W/m^2; ao: 0..1; height: metres), texels that
  were inside geometry (valid fraction below ``min_valid_fraction``, so filled) in a colour the
  colour map does not have (cyan for irradiance, magenta for ao).
- ``irradiance_section.png``: a vertical slice of the sampled field along a line through the zone
  (by default east-west through the tallest point of the height map), computed with
  :mod:`bakefarm.sampler` -- the same trilinear lookup the engine does -- with the level heights
  as dashed lines and the highest geometry (height.exr) as a black line; where the sampled free
  fraction (A) is below 0.5 the point is inside geometry and shown grey.  It shows the
  continuity in height.

Two renderers draw them: ``raster`` (the default: numpy and OpenImageIO through
:mod:`bakefarm.raster`, tens of milliseconds for a 512 zone) and ``matplotlib`` (Agg, the first
renderer: about a second a picture, kept as the benchmarks' baseline; ``BAKEFARM_PREVIEWS=matplotlib``).
Either writes no time stamps, so the same texture gives the same bytes.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RENDERERS", "renderer", "contact_sheet", "cross_section", "write_texture_previews"]

RENDERERS = ("raster", "matplotlib")


def renderer(name: str | None = None) -> str:
    """The preview renderer: ``name``, else ``$BAKEFARM_PREVIEWS``, else ``raster``."""
    name = name or os.environ.get("BAKEFARM_PREVIEWS") or "raster"
    if name not in RENDERERS:
        raise ValueError(f"BAKEFARM_PREVIEWS={name!r}: expected one of {', '.join(RENDERERS)}")
    return name

# inside geometry (filled): a colour the colour map lacks
INVALID_RGBA = {"irradiance": (0.0, 0.85, 1.0, 1.0), "ao": (1.0, 0.0, 1.0, 1.0)}
_METADATA = {"Software": None}


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 8, "svg.hashsalt": "bakefarm", "path.simplify": False})
    return plt


def _luminance(rgb: np.ndarray) -> np.ndarray:
    return 0.2126 * rgb[..., 0] + 0.7152 * rgb[..., 1] + 0.0722 * rgb[..., 2]


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    fig.savefig(tmp, dpi=100, metadata=_METADATA)
    os.replace(tmp, path)
    return path


def _log_norm(values: Sequence[np.ndarray]):
    from matplotlib.colors import LogNorm

    pos = np.concatenate([v[np.isfinite(v) & (v > 0)].ravel() for v in values] or [np.ones(1)])
    if pos.size == 0:
        pos = np.ones(1)
    lo, hi = np.percentile(pos, [1.0, 99.5])
    lo = max(float(lo), float(hi) * 1e-4, 1e-6)
    hi = max(float(hi), lo * 1.01)
    return LogNorm(vmin=lo, vmax=hi)


def contact_sheet(product: str, levels: Sequence[np.ndarray], valid: Sequence[np.ndarray] | None,
                  desc: Mapping[str, Any], out_path: Path | str, min_valid_fraction: float = 0.05, *,
                  render: str | None = None) -> Path:
    """One panel per level (values ``(s, s, C)``), common false-colour scale, invalid texels cyan."""
    if renderer(render) == "raster":
        from .texpreview_raster import raster_contact_sheet

        return raster_contact_sheet(product, levels, valid, desc, Path(out_path), min_valid_fraction)
    plt = _plt()
    from matplotlib.colors import Normalize
    from matplotlib.patches import Patch

    b = desc["bounds"]
    extent = (b["x0"], b["x1"], b["z1"], b["z0"])  # row 0 = z0 at the top: north up
    heights = desc.get("levels") or []
    n = len(levels)
    cols = min(n, 3 if n <= 9 else 4)
    rows = (n + cols - 1) // cols
    aspect = (b["z1"] - b["z0"]) / (b["x1"] - b["x0"])
    pw = 3.0
    fig, axes = plt.subplots(rows, cols, figsize=(pw * cols + 1.7, pw * aspect * rows + 0.9),
                             squeeze=False)
    fig.subplots_adjust(left=0.75 / (pw * cols + 1.7), right=1.0 - 1.25 / (pw * cols + 1.7),
                        top=1.0 - 0.75 / (pw * aspect * rows + 0.9), bottom=0.4 / (pw * aspect * rows + 0.9),
                        wspace=0.22, hspace=0.32)
    if product == "irradiance":
        shown = [_luminance(lv[..., :3]) for lv in levels]
        norm = _log_norm([s[v >= min_valid_fraction] if valid is not None else s
                          for s, v in zip(shown, valid or [None] * n, strict=False)])
        cmap, label = "inferno", "luminance of A (W/m^2, log scale)"
    elif product == "ao":
        shown = [lv[..., 0] for lv in levels]
        norm, cmap, label = Normalize(0.0, 1.0), "viridis", "AO: unoccluded fraction"
    else:
        shown = [np.where(lv[..., 0] > -9999.0, lv[..., 0], np.nan) for lv in levels]
        fin = np.concatenate([s[np.isfinite(s)] for s in shown] or [np.zeros(1)])
        lo, hi = (float(fin.min()), float(fin.max())) if fin.size else (0.0, 1.0)
        norm, cmap, label = Normalize(lo, max(hi, lo + 1e-3)), "terrain", "highest geometry (m); black = none"
    im = None
    for k in range(rows * cols):
        ax = axes[k // cols][k % cols]
        if k >= n:
            ax.axis("off")
            continue
        data = shown[k]
        cm = plt.get_cmap(cmap).with_extremes(bad="black")
        im = ax.imshow(np.ma.masked_invalid(data), cmap=cm, norm=norm, extent=extent,
                       interpolation="nearest", origin="upper")
        if valid is not None and product != "height":
            bad = valid[k] < min_valid_fraction
            if bad.any():
                over = np.zeros(bad.shape + (4,), np.float32)
                over[bad] = INVALID_RGBA[product]
                ax.imshow(over, extent=extent, interpolation="nearest", origin="upper")
        s = data.shape[0]
        title = f"L{k}  {s}x{s}"
        if product != "height" and k < len(heights):
            title = f"L{k}  h = {heights[k]:g} m  ({s}x{s})"
        ax.set_title(title)
        ax.tick_params(labelsize=6)
        if k // cols == rows - 1:
            ax.set_xlabel("x (m, east)")
        if k % cols == 0:
            ax.set_ylabel("z (m, south)")
    right = 1.0 - 1.25 / (pw * cols + 1.7)
    cax = fig.add_axes((right + 0.25 / (pw * cols + 1.7), 0.12, 0.18 / (pw * cols + 1.7), 0.74))
    cb = fig.colorbar(im, cax=cax)
    cb.set_label(label)
    tod = f" {desc['tod']}" if desc.get("tod") else ""
    fig.suptitle(f"{desc['zone']}{tod}: {product}, {n} level{'s' if n > 1 else ''} "
                 f"({desc.get('samples')} samples/texel)", fontsize=10)
    if valid is not None and product != "height":
        fig.legend(handles=[Patch(color=INVALID_RGBA[product], label="inside geometry (filled)")],
                   loc="upper left", fontsize=7, frameon=False)
    path = _save(fig, Path(out_path))
    plt.close(fig)
    return path


def _section_line(desc: Mapping[str, Any], height_map: np.ndarray | None):
    b = desc["bounds"]
    z = 0.5 * (b["z0"] + b["z1"])
    if height_map is not None:
        hm = np.where(height_map > -9999.0, height_map, -np.inf)
        if np.isfinite(hm).any():
            iy, _ = np.unravel_index(int(np.argmax(hm)), hm.shape)
            z = b["z0"] + (iy + 0.5) * (b["z1"] - b["z0"]) / hm.shape[0]
    return (b["x0"], z), (b["x1"], z)


def cross_section(texture_path, out_path: Path | str, height_path=None,
                  line: tuple[tuple[float, float], tuple[float, float]] | None = None,
                  n_along: int = 640, n_up: int = 320, *, render: str | None = None) -> Path:
    """Vertical section of the sampled texture along ``line`` ((x, z) to (x, z)).  The texture
    and the height map are paths or :class:`bakefarm.sampler.ZoneTexture` s already read."""
    from .sampler import ZoneTexture

    tex = texture_path if isinstance(texture_path, ZoneTexture) else ZoneTexture.open(texture_path)
    desc = tex.description
    hmap = None
    if isinstance(height_path, ZoneTexture):
        hmap = height_path.levels[0][..., 0]
    elif height_path is not None and Path(height_path).is_file():
        hmap = ZoneTexture.open(height_path).levels[0][..., 0]
    line = line or _section_line(desc, hmap)
    if renderer(render) == "raster":
        from .texpreview_raster import raster_section

        return raster_section(tex, hmap, line, Path(out_path))
    plt = _plt()
    (xa, za), (xb, zb) = line
    heights = tex.heights
    top = heights[-1] * 1.15 if heights[-1] > 0 else 10.0
    bottom = min(0.0, heights[0] - 1.0)
    t = (np.arange(n_along) + 0.5) / n_along
    ys = bottom + (np.arange(n_up) + 0.5) / n_up * (top - bottom)
    T, Y = np.meshgrid(t, ys)
    X = xa + (xb - xa) * T
    Z = za + (zb - za) * T
    vals, _ = tex.sample(np.c_[X.ravel(), Y.ravel(), Z.ravel()])
    dist = np.hypot(xb - xa, zb - za)
    nch = vals.shape[1]
    if desc["product"] == "irradiance":
        img = _luminance(vals[:, :3]).reshape(n_up, n_along)
        free = vals[:, 3].reshape(n_up, n_along) if nch > 3 else np.ones_like(img)
        norm = _log_norm([img[free >= 0.5]])
        cmap, label = "inferno", "luminance of A (W/m^2, log scale)"
    else:
        from matplotlib.colors import Normalize

        img = vals[:, 0].reshape(n_up, n_along)
        free = np.ones_like(img)
        norm, cmap, label = Normalize(0.0, 1.0), "viridis", "AO"
    fig, axes = plt.subplots(2, 1, figsize=(9.0, 6.4))
    fig.subplots_adjust(left=0.07, right=0.86, top=0.91, bottom=0.08, hspace=0.28)
    zoom_top = min(top, max(heights[min(len(heights) - 1, 4)] * 1.25, 8.0))
    for ax, ytop, title in ((axes[0], top, "full height"), (axes[1], zoom_top, "near the ground")):
        im = ax.imshow(img, origin="lower", cmap=cmap, norm=norm, aspect="auto",
                       extent=(0.0, dist, bottom, top), interpolation="bilinear")
        inside = free < 0.5
        if inside.any():
            over = np.zeros(inside.shape + (4,), np.float32)
            over[inside] = (0.55, 0.55, 0.55, 1.0)
            ax.imshow(over, origin="lower", aspect="auto", extent=(0.0, dist, bottom, top),
                      interpolation="nearest")
        last_label = -np.inf
        for k, h in enumerate(heights):
            if bottom <= h <= ytop:
                ax.axhline(h, color="white", lw=0.5, ls="--", alpha=0.7)
                if h - last_label >= 0.035 * (ytop - bottom):  # labels must not overlap
                    ax.text(dist * 0.995, h, f"L{k} {h:g} m", color="white", fontsize=6,
                            ha="right", va="bottom")
                    last_label = h
        if hmap is not None:
            b = desc["bounds"]
            s = hmap.shape[0]
            ix = np.clip(((X[0] - b["x0"]) / (b["x1"] - b["x0"]) * s).astype(int), 0, s - 1)
            iz = np.clip(((Z[0] - b["z0"]) / (b["z1"] - b["z0"]) * s).astype(int), 0, s - 1)
            prof = hmap[iz, ix]
            prof = np.where(prof > -9999.0, prof, np.nan)
            ax.plot(t * dist, prof, color="black", lw=0.9, label="highest geometry")
        ax.set_ylim(bottom, ytop)
        ax.set_xlim(0.0, dist)
        ax.set_ylabel("y (m)")
        ax.set_title(title, fontsize=8)
    axes[1].set_xlabel(f"distance along ({xa:g}, {za:g}) -> ({xb:g}, {zb:g}) (m)")
    cb = fig.colorbar(im, cax=fig.add_axes((0.88, 0.12, 0.02, 0.74)))
    cb.set_label(label)
    tod = f" {desc['tod']}" if desc.get("tod") else ""
    fig.suptitle(f"{desc['zone']}{tod}: vertical section of the trilinear lookup "
                 f"(grey: inside geometry)", fontsize=10)
    path = _save(fig, Path(out_path))
    plt.close(fig)
    return path


def write_texture_previews(res, sets: Mapping[str, Any], out_dir: Path | str,
                           chains: Mapping[str, Sequence[np.ndarray]] | None = None) -> list[Path]:
    """Contact sheets for every assembled product and the irradiance (else ao) cross-section.
    ``chains`` are the textures' levels as written (half floats), when the caller has them: the
    section then samples them instead of reading the files again."""
    from .sampler import ZoneTexture

    def texture(product: str):
        if chains is None or product not in chains:
            return res.textures.get(product)
        desc = res.descriptions[product]
        n = int(desc["num_levels"])
        levels = [np.asarray(lv, np.float32).astype(np.float16).astype(np.float32) if product != "height"
                  else np.asarray(lv, np.float32) for lv in chains[product][:n]]
        return ZoneTexture(levels, desc, list(desc["channels"]), res.textures.get(product))

    def sheet(product: str, s) -> Path:
        mvf = float(s.attrs.get("bakefarm:min_valid_fraction", 0.05))
        levels = [np.concatenate([img.values.reshape(img.size, img.size, -1)], axis=2) for img in s.images]
        valid = [np.asarray(img.valid, np.float32) for img in s.images]
        return contact_sheet(product, levels, valid, res.descriptions[product], out / f"{product}_contact.png", mvf)

    out = Path(out_dir)
    pictures = [functools.partial(sheet, product, s) for product, s in sets.items()]
    for product in ("irradiance", "ao"):
        if product in res.textures:
            pictures.append(lambda product=product: cross_section(texture(product), out / f"{product}_section.png",
                                                                  texture("height")))
            break
    if renderer() != "raster" or len(pictures) < 2:  # matplotlib's pyplot is not thread-safe
        return [draw() for draw in pictures]
    # numpy, zlib and OpenImageIO leave the interpreter lock: the pictures of a texture are drawn
    # side by side (the section and the contact sheet each take about as long as the texture's
    # EXR encode, and the last product's assembly is on the path to its check-in); same bytes
    with ThreadPoolExecutor(min(len(pictures), os.cpu_count() or 1), thread_name_prefix="bakefarm-preview") as pool:
        return [f.result() for f in [pool.submit(draw) for draw in pictures]]  # in the order above
