"""Where a finished irradiance bake's samples went, level by level (issue 13's 60 s line): the
share of texels at the sample cap and of the samples they took, whether those texels are dark
(below a tenth of the level mean) or mostly inside solids (valid fraction below one half), their
stated relative error at the cap, and the samples a target floored at 5 % of the level mean would
have taken (a texel's samples scaled by (stated error / floored target)^2, kept within the first
check and the samples it took).  Reads the slices of any bake folder; bakes nothing.

    python -m bakefarm_tools.bench.sample_budget BAKE_DIR [--target 0.01] [--level-factor 0.7071]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bakefarm.estimators import FINAL_LEVEL_FACTOR, FINAL_MIN_SAMPLES, FINAL_TARGET
from bakefarm.slices import read_exr

LUMINANCE = (0.2126, 0.7152, 0.0722)
FLOOR = 0.05  # of the level mean, as the benchmarks' per-texel error


def _lum(c: dict, prefix: str = "") -> np.ndarray:
    return sum(w * c[f"{prefix}{ch}"].astype(np.float64) for w, ch in zip(LUMINANCE, "RGB", strict=True))


def level_budget(c: dict, cap: int, target: float, first_check: int = FINAL_MIN_SAMPLES) -> dict:
    """One level's figures from its slice channels ``c`` (R, G, B, n, valid, se.R/G/B); a texel's
    floored need is kept within ``first_check`` (the bake's) and the samples it took."""
    n = c["n"].astype(np.float64)
    valid = c["valid"]
    lum, se = _lum(c), _lum(c, "se.")
    free = valid > FLOOR
    mean = float(lum[free].mean()) if free.any() else 0.0
    capped = n >= cap
    floored = np.maximum(lum, FLOOR * mean)
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(free & (floored > 0), n * (se / (target * floored)) ** 2, n)
    need = np.where(free & (n > first_check), np.clip(need, first_check, n), n)
    rel = np.where(lum > 0, se / np.where(lum > 0, lum, 1), 0)
    return {
        "texels": int(n.size),
        "samples": float(n.sum()),
        "capped": float(capped.mean()),
        "capped_samples": float(n[capped].sum() / n.sum()) if n.sum() else 0.0,
        "capped_dark": float(np.mean(lum[capped] < 0.1 * mean)) if capped.any() else 0.0,
        "capped_inside": float(np.mean(valid[capped] < 0.5)) if capped.any() else 0.0,
        "capped_rel_se": float(np.median(rel[capped])) if capped.any() else 0.0,
        "floored_samples": float(need.sum()),
    }


def budget(bake_dir: Path, target: float = FINAL_TARGET, factor: float = FINAL_LEVEL_FACTOR) -> list[dict]:
    """Every irradiance level of ``bake_dir/slices`` (the cap: the slices' ``bakefarm:samples``; the
    first check: the manifest's ``settings.min_samples``, the final's default without one)."""
    manifest = bake_dir / "manifest.json"
    settings = json.loads(manifest.read_text()).get("settings", {}) if manifest.is_file() else {}
    first_check = int(settings.get("min_samples") or FINAL_MIN_SAMPLES)
    out = []
    for k in range(64):
        path = bake_dir / "slices" / f"irradiance_L{k}.exr"
        if not path.exists():
            break
        c, attrs, _ = read_exr(path)
        out.append({"level": k, **level_budget(c, int(attrs["bakefarm:samples"]), target * factor**k, first_check)})
    if not out:
        raise SystemExit(f"{bake_dir / 'slices'}: no irradiance_L*.exr")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bakefarm_tools.bench.sample_budget", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bake_dir", type=Path)
    p.add_argument("--target", type=float, default=FINAL_TARGET, help="level 0's target relative error")
    p.add_argument("--level-factor", type=float, default=FINAL_LEVEL_FACTOR, help="level k's target = target x f^k")
    args = p.parse_args(argv)
    rows = budget(args.bake_dir, args.target, args.level_factor)
    for r in rows:
        print(f"L{r['level']}: {r['texels']} texels, {r['samples'] / 1e6:.1f} M samples; at the cap "
              f"{100 * r['capped']:.1f} % of texels holding {100 * r['capped_samples']:.0f} % of the samples "
              f"(dark {100 * r['capped_dark']:.0f} %, mostly inside {100 * r['capped_inside']:.0f} %, stated "
              f"error {100 * r['capped_rel_se']:.2f} %); a floored target: "
              f"{100 * r['floored_samples'] / r['samples']:.0f} %")
    total = sum(r["samples"] for r in rows)
    print(f"all levels: {total / 1e6:.1f} M samples; a target floored at {FLOOR:g} x the level mean would take "
          f"{100 * sum(r['floored_samples'] for r in rows) / total:.0f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
