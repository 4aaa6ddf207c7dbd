"""Upload checks: a result must be a readable EXR of the job's tile size with its product's channels."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import OpenImageIO as oiio

__all__ = ["ResultInvalid", "EXPECTED_CHANNELS", "verify_result"]

#: docs/job-format.md, "Result: one EXR per job"
EXPECTED_CHANNELS = {
    "irradiance": ("R", "G", "B", "valid", "n", "var.R", "var.G", "var.B"),
    "ao": ("Y", "valid", "n", "var.Y"),
    "height": ("Y", "valid"),
}
_TMP = Path("/dev/shm") if os.access("/dev/shm", os.W_OK) else None


class ResultInvalid(Exception):
    def __init__(self, message: str, field: str = "body"):
        super().__init__(message)
        self.field = field


def verify_result(data: bytes, *, product: str, width: int, height: int, job_id: str | None = None) -> None:
    """Raise ResultInvalid unless ``data`` is the EXR a job of this product and tile size writes."""
    if data[:4] != b"\x76\x2f\x31\x01":
        raise ResultInvalid("not an OpenEXR file (bad magic number)")
    fd, tmp = tempfile.mkstemp(suffix=".exr", dir=_TMP)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        inp = oiio.ImageInput.open(tmp)
        if inp is None:
            raise ResultInvalid(f"unreadable EXR header: {oiio.geterror() or 'unknown error'}")
        try:
            spec = inp.spec()
            fmt = inp.format_name()
        finally:
            inp.close()
    finally:
        os.unlink(tmp)
    if fmt != "openexr":
        raise ResultInvalid(f"not an OpenEXR file (read as {fmt})")
    if (spec.width, spec.height) != (width, height):
        raise ResultInvalid(f"is {spec.width}x{spec.height}, the job's tile is {width}x{height}")
    have = set(spec.channelnames)
    missing = [c for c in EXPECTED_CHANNELS[product] if c not in have]
    if missing:
        raise ResultInvalid(f"channels {', '.join(missing)} missing for product {product} "
                            f"(has {', '.join(sorted(have))})")
    got = spec.getattribute("bakefarm:job_id")
    if job_id is not None and got is not None and got != job_id:
        raise ResultInvalid(f"header bakefarm:job_id = {got!r}, the lease is for {job_id!r}")
