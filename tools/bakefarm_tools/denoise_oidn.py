"""Open Image Denoise (pyoidn) for baked slices, as a post-process outside the bake (off by default).

Each level slice is an HDR image (W/m^2). OIDN's ``RT`` filter (``hdr``) gets it with two
auxiliary images made from what the bake already has, which stand in for what a renderer's
albedo and normal buffers tell the network -- where edges are that the noise must not blur
(``RTLightmap``, made for HDR lightmaps, takes none; the benchmark measures both):

- albedo-like (all in 0..1): R = ambient occlusion, G = valid (free-space) fraction, B = the
  clearance to the surfaces below, (h_k - height) / CLEARANCE_M clipped to 0..1, where height is
  the height map (highest geometry under the texel) at the slice's height h_k;
- normal-like: the normal of the height map clipped to h_k +- CLEARANCE_M (so walls beside the
  slice are steep, far roofs and the open ground flat), in -1..1.

These are features of the geometry, smooth and (AO aside) nearly noise-free, so ``cleanAux`` is
a choice the benchmark measures. The default, ``aux="geometry"``, leaves AO out (its noise and
shading, read as albedo, moved the analytic planes by -0.25 to -0.39 %): a grey albedo = valid
fraction and the normal-like image. Invalid texels (inside geometry) are filled from their
neighbours first so no black bleeds in, and come back unchanged: the slice fill does them.

Before the blend, OIDN's output is scaled so the level's valid texels keep the baked (unbiased)
sum: OIDN takes the energy of fireflies away with them. Then the blend by the stated error: a
texel whose relative standard error (pooled over its 3x3 neighbourhood, pooled_relative_error2)
is at or below ``target`` keeps its baked value; above it, weight 1 - (target / error)^2 goes to
OIDN's value, so the texels the noise dominates take the denoised value and converged ones are
untouched (the bias goes to 0 as the samples grow). Levels smaller than ``min_size`` texels a
side (the top of the mip chain, averaged over large texels) are returned as baked; with the
padding OIDN runs on any size, and the benchmark measures both.

OIDN on the CPU runs with a fixed number of threads (``THREADS``) and no thread affinity, so the
same input gives the same bytes (tests/test_denoise_oidn.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bakefarm.slices import fill_invalid

__all__ = ["CLEARANCE_M", "LUMA", "PAD", "THREADS", "OidnSettings", "aux_images", "denoise_level_oidn", "oidn_filter"]

LUMA = np.array([0.2126, 0.7152, 0.0722])
#: metres over which the clearance feature and the height-map normal saturate
CLEARANCE_M = 10.0
#: OIDN CPU threads: fixed, so the result cannot depend on the machine's cores (on this machine
#: 1, 2, 4 threads and OIDN's own choice gave the same bytes; tests/test_denoise_oidn.py)
THREADS = 2
#: texels of mirrored border added on every side before OIDN and cropped after: OIDN's own border
#: handling moves a constant image by up to 4 % in its outer texels (0.05 % with this padding)
PAD = 16
NO_HIT = -9999.0  # the height map's "nothing below" is -10000


@dataclass(frozen=True)
class OidnSettings:
    """What the denoiser does. The defaults are the variant whose added per-texel bias the benchmark
    measured below 1 % at 256 samples on every day and agreement scene (docs/results.md, "Denoiser for
    slices"): RT with the geometry aux images (valid fraction, height-map normal) marked clean,
    blended by the stated error at 2 %, OIDN's output scaled to keep each level's sum, levels from
    16x16 up. ``filter_type="RTLightmap"`` removes more noise and adds more bias."""

    filter_type: str = "RT"  # OIDN's filter for rendered images, or "RTLightmap" (HDR lightmaps, no aux images)
    aux: str = "geometry"  # RT only: "ao": albedo-like (ao, valid, clearance) and normal-like images; "geometry":
    # grey albedo = valid fraction and the normal-like image (no AO, so no AO noise); "none": the colour alone
    clean_aux: bool = True  # RT: tell OIDN the aux images are noise-free (no prefiltering)
    target: float = 0.02  # blend: relative stated error at or below which a texel keeps its value (0: no blend)
    min_size: int = 16  # levels smaller than this a side are not denoised
    keep_sum: bool = True  # scale OIDN's output so the level's valid texels keep the baked sum (fireflies)
    quality: str = "high"


def _pyoidn():
    try:
        import pyoidn
    except ImportError as e:  # the runtime has no need of it; the tools' environment has
        raise RuntimeError(
            f"Open Image Denoise: the pyoidn package is not importable ({e}); `make build` installs it "
            "(scheduler/pyproject.toml, test extra)"
        ) from e
    return pyoidn


class _Oidn:
    """One OIDN CPU device for the process, with THREADS threads and affinity off."""

    def __init__(self):
        self.device = None

    def get(self):
        if self.device is None:
            pyoidn = _pyoidn()

            dev = pyoidn.Device(pyoidn.OIDN_DEVICE_TYPE_CPU)
            dev.set_int("numThreads", THREADS)
            dev.set_bool("setAffinity", False)
            dev.commit()
            err = dev.get_error()
            if err:
                raise RuntimeError(f"Open Image Denoise: CPU device: {err}")
            self.device = dev
        return self.device


_OIDN = _Oidn()


def oidn_filter(
    color: np.ndarray,
    albedo: np.ndarray | None = None,
    normal: np.ndarray | None = None,
    *,
    clean_aux: bool = False,
    quality: str = "high",
    filter_type: str = "RT",
) -> np.ndarray:
    """Run OIDN once on an (H, W, 3) HDR image; float32 in, float32 out."""
    pyoidn = _pyoidn()

    qualities = {"high": pyoidn.OIDN_QUALITY_HIGH, "balanced": pyoidn.OIDN_QUALITY_BALANCED}
    if quality not in qualities:
        raise ValueError(f"OIDN quality {quality!r}: one of {sorted(qualities)}")
    if filter_type not in ("RT", "RTLightmap"):
        raise ValueError(f"OIDN filter {filter_type!r}: RT or RTLightmap")
    dev = _OIDN.get()
    hh, ww = color.shape[:2]

    def padded(img):
        return np.ascontiguousarray(np.pad(img, ((PAD, PAD), (PAD, PAD), (0, 0)), mode="symmetric"), dtype=np.float32)

    color = padded(color)
    out = np.zeros_like(color)
    images = [("color", color)]
    if filter_type == "RT":
        images += [(n, padded(a)) for n, a in (("albedo", albedo), ("normal", normal)) if a is not None]
    flt = pyoidn.Filter(dev, filter_type)
    try:
        for name, img in images:
            flt.set_image(name, img, pyoidn.OIDN_FORMAT_FLOAT3)
        flt.set_image("output", out, pyoidn.OIDN_FORMAT_FLOAT3)
        flt.set_bool("hdr", True)
        if filter_type == "RT":
            flt.set_bool("cleanAux", bool(clean_aux and albedo is not None))
        flt.set_quality(qualities[quality])
        flt.commit()
        flt.execute()
        err = dev.get_error()
        if err:
            raise RuntimeError(f"Open Image Denoise: {filter_type} filter on {ww}x{hh} texels: {err}")
    finally:
        flt.release()
    return out[PAD : PAD + hh, PAD : PAD + ww]


def aux_images(ao: np.ndarray, valid: np.ndarray, height: np.ndarray, level_height: float, texel_m: float):
    """The albedo-like and normal-like (H, W, 3) images of one level (see the module doc)."""
    h = np.where(height > NO_HIT, height, level_height - CLEARANCE_M)
    h = np.clip(h, level_height - CLEARANCE_M, level_height + CLEARANCE_M)
    clearance = np.clip((level_height - h) / CLEARANCE_M, 0.0, 1.0)
    albedo = np.stack([np.clip(ao, 0, 1), np.clip(valid, 0, 1), clearance], -1)
    if h.shape[0] > 1 and h.shape[1] > 1:
        dz, dx = np.gradient(h, texel_m)
    else:
        dz = dx = np.zeros_like(h)
    nrm = np.stack([-dx, np.ones_like(h), -dz], -1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    return albedo, nrm


def relative_error(value: np.ndarray, se: np.ndarray) -> np.ndarray:
    """The stated relative error of the luminance (docs/slices.md, "Error"); inf where the mean is 0."""
    lum = value @ LUMA
    s = se @ LUMA
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(lum > 0, s / np.where(lum > 0, lum, 1.0), np.where(s > 0, np.inf, 0.0))


def pooled_relative_error2(value: np.ndarray, se: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """The squared stated relative error, averaged over each texel's valid 3x3 neighbourhood
    (capped at 1 first). One texel's stated error is itself an estimate from a few batches (on
    the gradient-sky plane it ranged 1.1-5 % where the true error was 3.6 %); the blend on it
    alone kept texels 4 stated errors from the truth as "converged". Pooling 9 texels makes it
    about 3x steadier; where the light changes fast the neighbours' errors are alike anyway."""
    rel2 = np.where(ok, np.minimum(relative_error(value, se) ** 2, 1.0), 0.0)
    num = np.pad(rel2, 1, mode="edge")
    cnt = np.pad(ok.astype(np.float64), 1, mode="edge")
    hh, ww = ok.shape
    tot = sum(num[dy : dy + hh, dx : dx + ww] for dy in range(3) for dx in range(3))
    n = sum(cnt[dy : dy + hh, dx : dx + ww] for dy in range(3) for dx in range(3))
    return np.where(n > 0, tot / np.maximum(n, 1), rel2)


def denoise_level_oidn(
    value: np.ndarray,
    valid: np.ndarray,
    se: np.ndarray,
    ao: np.ndarray | None = None,
    height: np.ndarray | None = None,
    level_height: float = 0.0,
    texel_m: float = 1.0,
    settings: OidnSettings = OidnSettings(),
    min_valid_fraction: float = 0.5,
) -> np.ndarray:
    """Denoise one level. ``value``, ``se`` (H, W, 3) (the slice's R, G, B and se.R, se.G, se.B);
    ``valid`` (H, W); ``ao``, ``height`` (H, W), the level's ao.Y and the height map at this
    level's resolution (RT with aux "geometry" needs the height, with "ao" both). Returns float64
    (H, W, 3)."""
    value = np.asarray(value, dtype=np.float64)
    hh, ww = valid.shape
    if min(hh, ww) < settings.min_size:
        return value.copy()
    ok = (valid >= min_valid_fraction) & (valid > 0) & np.isfinite(value).all(-1)
    if not ok.any():
        return value.copy()
    filled = fill_invalid(value, valid, min_valid_fraction).values.astype(np.float64)
    albedo = normal = None
    if settings.aux not in ("ao", "geometry", "none"):
        raise ValueError(f"OIDN aux {settings.aux!r}: ao, geometry or none")
    if settings.aux != "none" and settings.filter_type == "RT":
        if height is None or (settings.aux == "ao" and ao is None):
            raise ValueError(f"OIDN with aux images {settings.aux!r} needs the level's height (and ao)")
        ao_f = fill_invalid(ao, valid, min_valid_fraction).values if settings.aux == "ao" else np.ones(valid.shape)
        albedo, normal = aux_images(ao_f, valid, np.asarray(height, np.float64), level_height, texel_m)
        if settings.aux == "geometry":
            albedo = np.repeat(np.clip(valid, 0, 1)[..., None], 3, -1)
    den = oidn_filter(
        np.maximum(filled, 0.0),
        albedo,
        normal,
        clean_aux=settings.clean_aux,
        quality=settings.quality,
        filter_type=settings.filter_type,
    ).astype(np.float64)
    if settings.keep_sum:
        # the baked sum over the level is unbiased; a denoiser that removes fireflies lowers it
        # (-8 % at night, 16 samples): one factor per level on OIDN's output puts it back without moving detail
        # (before the blend, so texels the blend keeps stay as baked)
        base, got = float((value[ok] @ LUMA).sum()), float((den[ok] @ LUMA).sum())
        if base > 0 and got > 0:
            den = den * (base / got)
    if settings.target > 0:
        rel2 = pooled_relative_error2(value, np.asarray(se, np.float64), ok)
        alpha = np.where(rel2 > settings.target**2, 1.0 - settings.target**2 / np.maximum(rel2, 1e-300), 0.0)
        den = value + alpha[..., None] * (den - value)
    return np.where(ok[..., None], den, value)
