"""What changed in the light: the checked-in texture (before) against a preview's (after).

- :func:`largest_change`: the texel whose value changed most -- the luminance of A in W/m^2
  for irradiance (texels in free space both before and after: a filled texel inside geometry
  is not light anyone sees), the unoccluded fraction for AO, metres for the height map -- with
  its world position (texel centre, the level's height) and the change relative to before.
- :func:`difference_pictures`: ``<product>_diff_contact.png`` (after - before at every level, one
  diverging scale, the largest change circled) and ``<product>_diff_section.png`` (a vertical
  section through the largest change, east-west, of the trilinear lookup the engine does:
  before, after, and after - before).  Both PNGs are deterministic (no time stamps).

The pictures go to ``.git/bakefarm/preview/<zone>/<tod or geom>/`` beside ``summary.txt``: inside
.git, so never committed and never in ``git status``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..sampler import ZoneTexture
from ..texpreview import _luminance, _plt, _save

__all__ = ["Change", "largest_change", "difference_pictures", "summary_line", "UNITS"]

UNITS = {"irradiance": "W/m^2", "ao": "", "height": "m"}
FREE = 0.5  # free-space fraction from which a texel is outside geometry (as the section pictures)
NO_HEIGHT = -9999.0


@dataclass(frozen=True)
class Change:
    product: str
    delta: float  # after - before
    before: float
    level: int
    x: float
    y: float
    z: float

    @property
    def percent(self) -> float | None:
        return None if self.before == 0 else 100.0 * self.delta / abs(self.before)


def _scalar(product: str, level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(value, counts) of a level: luminance / AO / height, and where it is meaningful."""
    if product == "irradiance":
        return _luminance(level[..., :3].astype(np.float64)), level[..., 3] >= FREE
    v = level[..., 0].astype(np.float64)
    return v, (v > NO_HEIGHT) if product == "height" else np.ones(v.shape, bool)


def comparable(before: ZoneTexture, after: ZoneTexture) -> bool:
    return (before.num_levels == after.num_levels and before.bounds == after.bounds
            and all(a.shape == b.shape for a, b in zip(before.levels, after.levels, strict=True)))


def differences(product: str, before: ZoneTexture, after: ZoneTexture) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per level: (after - before, mask of texels where both are meaningful)."""
    out = []
    for b, a in zip(before.levels, after.levels, strict=True):
        vb, mb = _scalar(product, b)
        va, ma = _scalar(product, a)
        out.append((va - vb, mb & ma))
    return out


def largest_change(product: str, before: ZoneTexture, after: ZoneTexture) -> Change | None:
    """The largest |after - before| (None: no texel changed)."""
    best = None
    x0, z0, x1, z1 = after.bounds
    heights = after.heights
    for k, (d, mask) in enumerate(differences(product, before, after)):
        use = mask if mask.any() else np.ones(d.shape, bool)
        mag = np.where(use, np.abs(d), -1.0)
        i = int(np.argmax(mag))
        iz, ix = np.unravel_index(i, d.shape)
        if mag[iz, ix] <= 0 or (best is not None and mag[iz, ix] <= abs(best.delta)):
            continue
        s = d.shape[0]
        vb, _ = _scalar(product, before.levels[k])
        best = Change(product, float(d[iz, ix]), float(vb[iz, ix]), k,
                      x0 + (ix + 0.5) * (x1 - x0) / s, float(heights[min(k, len(heights) - 1)]),
                      z0 + (iz + 0.5) * (z1 - z0) / s)
    return best


def summary_line(label: str, change: Change | None, *, note: str = "") -> str:
    """``harbour noon irradiance: largest change +12.3 W/m^2 (+4.5 %) at x 3.5, y 1, z -2.5 (level 0)``"""
    if note:
        return f"{label}: {note}"
    if change is None:
        return f"{label}: no texel changed"
    unit = UNITS[change.product]
    pct = change.percent
    rel = f" ({pct:+.1f} %)" if pct is not None else ""
    return (f"{label}: largest change {change.delta:+.4g}{' ' + unit if unit else ''}{rel} at "
            f"x {change.x:.4g}, y {change.y:.4g}, z {change.z:.4g} (level {change.level})")


def _diff_contact(product: str, diffs, after: ZoneTexture, change: Change | None, title: str, out: Path) -> Path:
    plt = _plt()
    from matplotlib.colors import Normalize

    x0, z0, x1, z1 = after.bounds
    extent = (x0, x1, z1, z0)  # north up, as the contact sheets
    n = len(diffs)
    cols = min(n, 3 if n <= 9 else 4)
    rows = (n + cols - 1) // cols
    lim = max([float(np.abs(d[m]).max()) if m.any() else 0.0 for d, m in diffs] + [1e-9])
    norm = Normalize(-lim, lim)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols + 1.6, 3.0 * rows + 0.9), squeeze=False)
    fig.subplots_adjust(left=0.08, right=0.86, top=0.88, bottom=0.08, wspace=0.25, hspace=0.35)
    im = None
    for k in range(rows * cols):
        ax = axes[k // cols][k % cols]
        if k >= n:
            ax.axis("off")
            continue
        d, m = diffs[k]
        im = ax.imshow(np.where(m, d, np.nan), cmap=plt.get_cmap("RdBu_r").with_extremes(bad="0.6"), norm=norm,
                       extent=extent, interpolation="nearest", origin="upper")
        if change is not None and change.level == k:
            ax.plot([change.x], [change.z], marker="o", mfc="none", mec="black", ms=10, mew=1.2)
        h = after.heights[k] if k < len(after.heights) else 0.0
        ax.set_title(f"L{k}" + (f"  h = {h:g} m" if product != "height" else ""), fontsize=8)
        ax.tick_params(labelsize=6)
    cb = fig.colorbar(im, cax=fig.add_axes((0.88, 0.12, 0.02, 0.72)))
    unit = UNITS[product]
    cb.set_label(f"after - before{' (' + unit + ')' if unit else ''}; grey: inside geometry")
    fig.suptitle(title, fontsize=10)
    path = _save(fig, out)
    plt.close(fig)
    return path


def _diff_section(product: str, before: ZoneTexture, after: ZoneTexture, change: Change | None, title: str,
                  out: Path, n_along: int = 480, n_up: int = 200) -> Path:
    plt = _plt()
    from matplotlib.colors import Normalize

    x0, z0, x1, z1 = after.bounds
    z = change.z if change is not None else 0.5 * (z0 + z1)
    heights = after.heights
    top = heights[-1] * 1.15 if heights[-1] > 0 else 10.0
    bottom = min(0.0, heights[0] - 1.0)
    xs = x0 + (np.arange(n_along) + 0.5) / n_along * (x1 - x0)
    ys = bottom + (np.arange(n_up) + 0.5) / n_up * (top - bottom)
    X, Y = np.meshgrid(xs, ys)
    pts = np.c_[X.ravel(), Y.ravel(), np.full(X.size, z)]
    vb, _ = before.sample(pts)
    va, _ = after.sample(pts)
    if product == "irradiance":
        sb, sa = _luminance(vb[:, :3]), _luminance(va[:, :3])
    else:
        sb, sa = vb[:, 0], va[:, 0]
    sb, sa = sb.reshape(n_up, n_along), sa.reshape(n_up, n_along)
    d = sa - sb
    lim = max(float(np.abs(d).max()), 1e-9)
    lo, hi = float(min(sb.min(), sa.min())), float(max(sb.max(), sa.max()))
    fig, axes = plt.subplots(3, 1, figsize=(9.0, 7.5), sharex=True)
    fig.subplots_adjust(left=0.08, right=0.86, top=0.92, bottom=0.07, hspace=0.25)
    unit = UNITS[product]
    panels = ((sb, "before (checked in)", "inferno", Normalize(lo, max(hi, lo + 1e-9))),
              (sa, "after (preview)", "inferno", Normalize(lo, max(hi, lo + 1e-9))),
              (d, "after - before", "RdBu_r", Normalize(-lim, lim)))
    for ax, (img, name, cmap, norm) in zip(axes, panels, strict=True):
        im = ax.imshow(img, origin="lower", cmap=cmap, norm=norm, aspect="auto", extent=(x0, x1, bottom, top),
                       interpolation="bilinear")
        for h in heights:
            ax.axhline(h, color="white", lw=0.4, ls="--", alpha=0.6)
        if change is not None:
            ax.plot([change.x], [change.y], marker="o", mfc="none", mec="black", ms=9, mew=1.0)
        ax.set_ylabel("y (m)")
        ax.set_title(name, fontsize=8)
        box = ax.get_position()
        cb = fig.colorbar(im, cax=fig.add_axes((0.88, box.y0, 0.015, box.height)))
        cb.ax.tick_params(labelsize=6)
        if unit:
            cb.set_label(unit, fontsize=7)
    axes[-1].set_xlabel(f"x (m, east) at z = {z:.4g} m")
    fig.suptitle(title, fontsize=10)
    path = _save(fig, out)
    plt.close(fig)
    return path


def difference_pictures(product: str, before_path: Path, after_path: Path, out_dir: Path,
                        label: str) -> tuple[str, list[Path]]:
    """Compare two textures; (summary line, pictures written) -- see the module docstring."""
    before = ZoneTexture.open(before_path)
    after = ZoneTexture.open(after_path)
    if not comparable(before, after):
        return summary_line(label, None, note="its levels, resolution or bounds changed: no texel-wise "
                                              "difference with the check-in"), []
    change = largest_change(product, before, after)
    diffs = differences(product, before, after)
    out_dir.mkdir(parents=True, exist_ok=True)
    line = summary_line(label, change)
    pics = [_diff_contact(product, diffs, after, change, f"{label}: after - before", out_dir /
                          f"{product}_diff_contact.png")]
    if product != "height":
        pics.append(_diff_section(product, before, after, change, f"{label}: section through the largest change",
                                  out_dir / f"{product}_diff_section.png"))
    (out_dir / f"{product}_summary.txt").write_text(line + "\n", encoding="utf-8")
    return line, pics
