"""Upload checks: a result must be a readable EXR of the job's tile size with its product's
channels, and every texel's pixels must be what docs/job-format.md promises.

The header is checked, then every channel of every scanline is read (a truncated or
overwritten file fails there: its chunks do not decompress) and the values are checked per
channel.  The plain form workers write is read from memory (exr_memory.py); anything else goes
to OpenImageIO, whose Python binding reads only files, through one temporary file in /dev/shm
(RAM) when it is writable.
"""

from __future__ import annotations

import os
import tempfile
import threading
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from .exr_memory import Unsupported, read_header

__all__ = ["ResultInvalid", "EXPECTED_CHANNELS", "verify_result", "verify_result_file", "check_pixels"]

#: docs/job-format.md, "Result: one EXR per job"
EXPECTED_CHANNELS = {
    "irradiance": ("R", "G", "B", "valid", "n", "var.R", "var.G", "var.B"),
    "ao": ("Y", "valid", "n", "var.Y"),
    "height": ("Y", "valid"),
}
#: The product's value channels and the closed range each value must lie in where the texel is valid.
VALUE_RANGE = {
    "irradiance": (("R", "G", "B"), 0.0, np.inf),
    "ao": (("Y",), 0.0, 1.0),
    "height": (("Y",), -np.inf, np.inf),
}
_TMP = Path("/dev/shm") if os.access("/dev/shm", os.W_OK) else None
_MAGIC = b"\x76\x2f\x31\x01"


class ResultInvalid(Exception):
    """A refused upload.  ``check`` names the rule that failed (shown to the worker)."""

    def __init__(self, message: str, field: str = "body", check: str = "format"):
        super().__init__(message)
        self.field = field
        self.check = check


def verify_result(data: bytes, *, product: str, width: int, height: int, job_id: str | None = None) -> None:
    """Raise ResultInvalid unless ``data`` is the EXR a job of this product and tile size writes."""
    if data[:4] != _MAGIC:
        raise ResultInvalid("not an OpenEXR file (bad magic number)", check="format")
    try:  # the plain form from memory; OpenImageIO decides everything else
        header = read_header(data)
    except Unsupported:
        header = None
    if header is not None:
        _check_header("openexr", header, product=product, width=width, height=height, job_id=job_id)
        try:
            channels = header.pixels()
        except Unsupported:
            pass  # OpenImageIO says what is wrong with the chunks
        else:
            check_pixels(channels, product)
            return
    _verify_with_oiio(data, product=product, width=width, height=height, job_id=job_id)


def _verify_with_oiio(data: bytes, *, product: str, width: int, height: int, job_id: str | None) -> None:
    # one name per thread, created exclusively (mkstemp's random names cost more than the write
    # of a small tile); a name left by a dead process of the same pid: mkstemp after all
    tmp = os.path.join(_TMP or tempfile.gettempdir(), f"bakefarm-verify-{os.getpid()}-{threading.get_ident()}.exr")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        fd, tmp = tempfile.mkstemp(suffix=".exr", dir=_TMP)
    try:
        try:
            _write_all(fd, data)
        finally:
            os.close(fd)
        _verify_exr(tmp, product=product, width=width, height=height, job_id=job_id)
    finally:
        os.unlink(tmp)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def verify_result_file(path: str | Path, *, product: str, width: int, height: int, job_id: str | None = None) -> None:
    """:func:`verify_result` of a file: one open, header then every pixel of every channel."""
    with open(path, "rb") as f:
        if f.read(4) != _MAGIC:
            raise ResultInvalid("not an OpenEXR file (bad magic number)", check="format")
    _verify_exr(path, product=product, width=width, height=height, job_id=job_id)


def _verify_exr(path: str | Path, *, product: str, width: int, height: int, job_id: str | None) -> None:
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise ResultInvalid(f"unreadable EXR header: {_error(oiio.geterror)}", check="header")
    try:
        spec = inp.spec()
        _check_header(inp.format_name(), spec, product=product, width=width, height=height, job_id=job_id)
        pixels = inp.read_image(0, spec.nchannels, oiio.FLOAT)
        if pixels is None or inp.has_error:
            why = _error(inp.geterror)
            raise ResultInvalid(f"pixels unreadable ({why}): the file is truncated or corrupt", check="pixels")
    finally:
        inp.close()
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    check_pixels({name: pixels[:, :, i] for i, name in enumerate(spec.channelnames)}, product)


def _error(geterror) -> str:
    """OIIO's error text; it may quote the file's own (binary) bytes, which the binding
    cannot decode."""
    try:
        return geterror().strip() or "unknown error"
    except UnicodeDecodeError:
        return "undecodable error text (the file holds garbage)"


def _check_header(fmt: str, spec, *, product: str, width: int, height: int, job_id: str | None) -> None:
    if fmt != "openexr":
        raise ResultInvalid(f"not an OpenEXR file (read as {fmt})", check="format")
    if (spec.width, spec.height) != (width, height):
        raise ResultInvalid(f"is {spec.width}x{spec.height}, the job's tile is {width}x{height}", check="size")
    if spec.depth > 1 or spec.deep:
        raise ResultInvalid("is a volume or deep image, not a flat tile", check="format")
    have = set(spec.channelnames)
    missing = [c for c in EXPECTED_CHANNELS[product] if c not in have]
    if missing:
        raise ResultInvalid(
            f"channels {', '.join(missing)} missing for product {product} (has {', '.join(sorted(have))})",
            check="channels",
        )
    got = spec.getattribute("bakefarm:job_id")
    # not isinstance first: a fuzzed header can hold an array here, whose != is elementwise
    if job_id is not None and got is not None and (not isinstance(got, str) or got != job_id):
        raise ResultInvalid(f"header bakefarm:job_id = {got!r}, the lease is for {job_id!r}", check="job_id")
    got = spec.getattribute("bakefarm:product")
    if got is not None and (not isinstance(got, str) or got != product):
        raise ResultInvalid(f"header bakefarm:product = {got!r}, the job bakes {product!r}", check="product")


def _first_bad(mask: np.ndarray) -> str:
    y, x = np.argwhere(mask)[0]
    return f"texel ({x}, {y})"


def check_pixels(channels: dict[str, np.ndarray], product: str) -> None:
    """The value rules of docs/job-format.md, "What the farm checks": ``valid`` in [0, 1]
    everywhere; ``n`` finite and >= 0 everywhere; where a texel is valid (``valid`` > 0) the
    product's values finite and in range (irradiance >= 0, ao in [0, 1], height finite) and
    the variances finite and >= 0.  Invalid texels may hold anything: the stitcher fills them."""
    valid = channels["valid"]
    bad = ~((valid >= 0.0) & (valid <= 1.0))  # NaN fails both
    if bad.any():
        raise ResultInvalid(
            f"channel valid is {valid[bad][0]!r} at {_first_bad(bad)}: must lie in [0, 1] ({int(bad.sum())} texels)",
            check="valid",
        )
    if "n" in channels:
        n = channels["n"]
        bad = ~(np.isfinite(n) & (n >= 0.0))
        if bad.any():
            raise ResultInvalid(
                f"channel n is {n[bad][0]!r} at {_first_bad(bad)}: must be a count >= 0 ({int(bad.sum())} texels)",
                check="n",
            )
    where = valid > 0.0
    names, lo, hi = VALUE_RANGE[product]
    for c in names:
        v = channels[c]
        bad = where & ~(np.isfinite(v) & (v >= lo) & (v <= hi))
        if bad.any():
            span = "finite" if lo == -np.inf else (f">= {lo:g}" if hi == np.inf else f"in [{lo:g}, {hi:g}]")
            raise ResultInvalid(
                f"channel {c} is {v[bad][0]!r} at valid {_first_bad(bad)}: {product} must be "
                f"{span} ({int(bad.sum())} texels)",
                check="range",
            )
    for c in (k for k in channels if k.startswith("var.")):
        v = channels[c]
        bad = where & ~(np.isfinite(v) & (v >= 0.0))
        if bad.any():
            raise ResultInvalid(
                f"channel {c} is {v[bad][0]!r} at valid {_first_bad(bad)}: a variance must be "
                f"finite and >= 0 ({int(bad.sum())} texels)",
                check="variance",
            )
