"""Denoise the irradiance slices of a finished bake into another folder (opt in; the bake itself never
denoises). Reads ``BAKE/slices/irradiance_L<k>.exr`` with their stated error ``se.*``, the height map
(``height_L0.exr``, its maximum over each level's texels) and ``ao_L<k>.exr``, runs
bakefarm_tools.denoise_oidn on every level with its defaults, and writes ``OUT/slices`` (the
irradiance slices denoised, R, G, B only: valid and the statistics channels as baked, and a
``bakefarm:denoiser`` attribute with the settings as JSON; the other slices copied) and
``OUT/manifest.json`` (the bake's, plus ``"denoiser"``), so ``bakefarm assemble OUT --out OUT`` makes
the textures. Its bias is measured in docs/results.md, "Denoiser for slices".

    python -m bakefarm_tools.denoise_slices BAKE_DIR --out OUT_DIR [--filter RT|RTLightmap]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
from pathlib import Path

import numpy as np

from bakefarm.slices import read_slice_exr, write_slice_exr

from .denoise_oidn import OidnSettings, denoise_level_oidn

__all__ = ["denoise_bake"]


def _level_height_map(h0: np.ndarray, size: int) -> np.ndarray:
    """The height map at a level of ``size`` texels a side: the highest geometry over its texels."""
    f = h0.shape[0] // size
    return h0.reshape(size, f, size, f).max(axis=(1, 3))


def denoise_bake(bake_dir: Path | str, out_dir: Path | str, settings: OidnSettings | None = None) -> list[Path]:
    """Write the denoised copy of ``bake_dir`` to ``out_dir`` (``settings``: OidnSettings() when None);
    returns the irradiance slices written."""
    settings = settings or OidnSettings()
    src, out = Path(bake_dir), Path(out_dir)
    slices = sorted((src / "slices").glob("irradiance_L*.exr"), key=lambda p: int(p.stem.split("_L")[1]))
    if not slices:
        raise FileNotFoundError(f"{src / 'slices'}: no irradiance_L<k>.exr (is {src} a bake folder?)")
    manifest_path = src / "manifest.json"
    if not manifest_path.is_file():
        raise FileNotFoundError(f"{manifest_path}: missing (the textures need the bake's manifest)")
    height_path = src / "slices" / "height_L0.exr"
    needs_height = settings.filter_type == "RT" and settings.aux != "none"
    if needs_height and not height_path.is_file():
        raise FileNotFoundError(f"{height_path}: missing (the {settings.aux} aux images need the height map)")
    h0 = read_slice_exr(height_path).values[:, :, 0] if height_path.is_file() else None
    (out / "slices").mkdir(parents=True, exist_ok=True)
    for p in sorted((src / "slices").glob("*.exr")):
        if not p.name.startswith("irradiance_"):
            shutil.copyfile(p, out / "slices" / p.name)
    settings_json = json.dumps({"oidn": dataclasses.asdict(settings)}, sort_keys=True)
    written = []
    for p in slices:
        img = read_slice_exr(p)
        k, size = img.level, img.size
        se = np.stack([img.stats.get(f"se.{c}", np.zeros((size, size), np.float32)) for c in "RGB"], -1)
        ao_path = src / "slices" / f"ao_L{k}.exr"
        ao = read_slice_exr(ao_path).values[:, :, 0] if ao_path.is_file() else None
        b = img.attrs["bakefarm:bounds"]
        den = denoise_level_oidn(
            img.values, img.valid, se, ao,
            None if h0 is None else _level_height_map(h0, size),
            float(img.attrs["bakefarm:height"]), (float(b[2]) - float(b[0])) / size, settings,
            float(img.attrs.get("bakefarm:min_valid_fraction", 0.5)),
        )  # fmt: skip
        img.values = den.astype(np.float32)
        attrs = {k2: v for k2, v in img.attrs.items() if k2.startswith("bakefarm:")}
        attrs["bakefarm:denoiser"] = settings_json
        written.append(write_slice_exr(out / "slices" / p.name, img, attrs))
    manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    manifest["denoiser"] = json.loads(settings_json)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bakefarm_tools.denoise_slices",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("bake_dir", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--filter", choices=("RT", "RTLightmap"), default=OidnSettings().filter_type)
    args = p.parse_args(argv)
    if args.out.resolve() == args.bake_dir.resolve():
        print("denoise_slices: --out must differ from the bake folder (the baked slices stay)", file=sys.stderr)
        return 2
    try:
        written = denoise_bake(args.bake_dir, args.out, OidnSettings(filter_type=args.filter))
    except (FileNotFoundError, KeyError, ValueError, RuntimeError) as e:
        print(f"denoise_slices: {e}", file=sys.stderr)
        return 1
    print(f"{len(written)} irradiance slices denoised into {args.out / 'slices'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
