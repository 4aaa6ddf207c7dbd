"""The in-memory reader of result uploads (bakefarm.farm.exr_memory) against OpenImageIO.

Its promise: whatever it reads, OpenEXR (through OpenImageIO) reads to the same pixels, bit for
bit; and the verifier decides every upload as it did when OpenImageIO read them all (accepted,
or refused by the same check).  Checked on the fuzz corpus (tiles baked by the real worker and
near-valid ones), on simulated tiles of each product and size, and on a fixed set of mutations
of each: truncations, bit flips and overwritten runs.
"""

from __future__ import annotations

import os
import random
import tempfile
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from bakefarm.farm import verify
from bakefarm.farm.exr_memory import Unsupported, read_header
from bakefarm_tools.farm_sim import result_exr

CORPUS = Path(__file__).resolve().parents[2] / "fuzz" / "corpus" / "verify_exr"
PRODUCTS = ("height", "ao", "irradiance")


def _oiio_pixels(data: bytes) -> dict[str, np.ndarray] | None:
    fd, path = tempfile.mkstemp(suffix=".exr")
    try:
        os.write(fd, data)
        os.close(fd)
        inp = oiio.ImageInput.open(path)
        if inp is None:
            oiio.geterror()
            return None
        spec = inp.spec()
        px = inp.read_image(0, spec.nchannels, oiio.FLOAT)
        bad = px is None or inp.has_error
        if bad:
            inp.geterror()
        inp.close()
        if bad:
            return None
        px = np.asarray(px, np.float32).reshape(spec.height, spec.width, spec.nchannels)
        return {n: px[:, :, i] for i, n in enumerate(spec.channelnames)}
    finally:
        os.unlink(path)


def _fast_pixels(data: bytes) -> dict[str, np.ndarray] | None:
    try:
        return read_header(data).pixels()
    except Unsupported:
        return None


def _decision(fn, data: bytes, product: str, size: int) -> str:
    try:
        fn(data, product=product, width=size, height=size, job_id=f"t-{product}")
    except verify.ResultInvalid as e:
        return e.check
    return "accepted"


def _before(data, **kw) -> None:
    """The verifier as it was: the magic number, then OpenImageIO for everything."""
    if data[:4] != b"\x76\x2f\x31\x01":
        raise verify.ResultInvalid("bad magic", check="format")
    verify._verify_with_oiio(data, **kw)


def _uploads() -> dict[str, tuple[bytes, int]]:
    out = {p.name: (p.read_bytes(), 8) for p in sorted(CORPUS.glob("*.exr"))}
    for product in PRODUCTS:
        for size in (1, 8, 33):
            job = {
                "job_id": f"t-{product}",
                "product": product,
                "level": 0,
                "samples": 4,
                "tile": {"x": 0, "y": 0, "width": size, "height": size},
            }
            out[f"simulated-{product}-{size}"] = (result_exr(job), size)
    return out


def _mutations(data: bytes, rng: random.Random, n: int) -> list[bytes]:
    out = [data[: rng.randrange(len(data))] for _ in range(n // 6)]
    for _ in range(n * 2 // 3):
        b = bytearray(data)
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
        out.append(bytes(b))
    while len(out) < n:
        b = bytearray(data)
        i = rng.randrange(len(b))
        b[i : i + 6] = bytes(rng.randrange(256) for _ in range(6))
        out.append(bytes(b[: len(data)]))
    return out


@pytest.mark.parametrize("name", sorted(_uploads()))
def test_memory_reader_agrees_with_openimageio(name):
    data, size = _uploads()[name]
    rng = random.Random(name)  # the same mutations every run
    read = 0
    for variant in [data, *_mutations(data, rng, 90)]:
        fast = _fast_pixels(variant)
        if fast is not None:
            read += 1
            ref = _oiio_pixels(variant)
            assert ref is not None, "read from memory, refused by OpenImageIO"
            assert sorted(fast) == sorted(ref)
            for ch in fast:
                assert np.array_equal(fast[ch].view(np.uint32), ref[ch].view(np.uint32)), ch
        for product in PRODUCTS:
            assert _decision(verify.verify_result, variant, product, size) == _decision(
                _before, variant, product, size
            ), product
    if not name.startswith("near-") and not name.startswith("crash-"):
        assert _fast_pixels(data) is not None, "a worker's tile is read from memory"
        assert read >= 1


def test_other_forms_go_to_openimageio():
    """A tiled file (or any other compression) is not read from memory, and OIIO still decides."""
    spec = oiio.ImageSpec(8, 8, 2, oiio.FLOAT)
    spec.channelnames = ("Y", "valid")
    spec.tile_width = spec.tile_height = 8
    spec.attribute("compression", "piz")
    fd, path = tempfile.mkstemp(suffix=".exr")
    os.close(fd)
    try:
        out = oiio.ImageOutput.create(path)
        assert out.open(path, spec)
        out.write_image(np.ones((8, 8, 2), np.float32))
        out.close()
        data = Path(path).read_bytes()
    finally:
        os.unlink(path)
    with pytest.raises(Unsupported):
        read_header(data)
    verify.verify_result(data, product="height", width=8, height=8)
    with pytest.raises(verify.ResultInvalid, match="is 8x8"):
        verify.verify_result(data, product="height", width=4, height=4)
