"""atheris harness: tile uploads through ``bakefarm.farm.verify.verify_result``.

The seeds are 8x8 tiles of each product baked by the real worker (fuzz/make_corpus.py), plus a
truncated one and one whose second half is zeros (issue 9 row 4). Each input is verified as an
8x8 tile of each product.

Property: verify_result returns (the upload is accepted) or raises ResultInvalid; never another
exception or a crash (OpenImageIO and OpenEXR run in this process, as in the service).

    .venv/bin/python fuzz/fuzz_verify_exr.py fuzz/corpus/verify_exr
"""

from __future__ import annotations

import sys

sys.path.insert(0, __import__("os").path.dirname(__file__))
import fixture  # noqa: E402

PRODUCTS = ("irradiance", "ao", "height")


def check(data: bytes) -> None:
    from bakefarm.farm.verify import ResultInvalid, verify_result

    for product in PRODUCTS:
        try:
            verify_result(data, product=product, width=8, height=8, job_id=f"fuzz-{product}")
        except ResultInvalid as e:
            assert str(e), "a refusal says why"


if __name__ == "__main__":
    fixture.main(check, ["bakefarm.farm.verify"])
