"""The bytes of an assembly, pinned: the same tiles give the same slices and textures on every
assembly path (issue 14: faster, streaming, parallel assembly; byte-identical results).

The fixture (tests/fixtures/assembly) is a 64-texel zone of three levels cut into 16-texel tiles
(16 + 4 + 1 tiles a product), baked once by the C++ worker and kept as files, so these digests
depend on the assembly code only, not on the baker.  The digests were taken at 5ba8248, before
issue 14's assembly work, with the Debian 12 OpenImageIO / OpenEXR of this tree; the irradiance and
ao slices again at 4721961, whose slices carry the baker's standard error (se.* channels, zero for
these older tiles) -- the textures and previews did not change there.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from bakefarm.bake import write_outputs
from bakefarm.plan import plan_jobs
from bakefarm.zones import load_lighting, load_zone

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "assembly"

#: the textures, slices and slice previews of the old assembly path (5ba8248; slices 4721961)
PINNED_SHA256 = {
    "irradiance": {
        "irradiance.exr": "2b82bb4476b7e82375492c2b0d34088a11631678f54629add226d61e2d2a68fa",
        "previews/irradiance_L0.png": "6c03ec39e8c1c505fda679a26b18d897f478786ac2d1b71866defc464a35a077",
        "previews/irradiance_L1.png": "5e06febb6b8b67dc8d2fc7d9228bc62b41bb804972677518397981eb1474df3c",
        "previews/irradiance_L2.png": "3142aa34e7c93c69b80ee37b6cd13a626733b866d08a12505f1ad7b0eaf3a867",
        "slices/irradiance_L0.exr": "1164b1686db2e7050b56158d24ddcc739147110e71853975e60ce594fb156a77",
        "slices/irradiance_L1.exr": "c1a6e32176c2d2feb9e966c87bb951633cae2a3950130efaac71507e76cb1cb9",
        "slices/irradiance_L2.exr": "f471636e9f253d2a2d5959b1d2c2e2fc74c955935b1d7794b53e3c111f91e561",
    },
    "ao": {
        "ao.exr": "169d9c73222bcd26156064ae7c47def23cc338da34c5cf1808b7c454cf23cb4e",
        "previews/ao_L0.png": "168c91fdca1d114b64a2dd77c71df54f05fe8a699e1e47f1645064055f3c7f05",
        "previews/ao_L1.png": "298f5b1ad46e13ea42562b11d507115ed590723e676ba9f08e533095f9d8d8bd",
        "previews/ao_L2.png": "f43d50672f60fae049d4b2ca0b11fb23dec3de8bb9294b8909b4a974f893a1c0",
        "slices/ao_L0.exr": "69c6c5e2f9ae86e5a73e3601df6df894cab4c68a6c5a6cf53d8ea787797c949d",
        "slices/ao_L1.exr": "ba6818c57522dc578eaf25a43a30457d10a83abae957e30a8fe54c2f55947750",
        "slices/ao_L2.exr": "3f9583155fc8cbe8d7c9d29e6ec85c51f50342c35ba0003ea7843bd665584d87",
    },
    "height": {
        "height.exr": "08e125f954c2e7b38a20570b94665802f232fca27820feeefd664a25b381ed9d",
        "previews/height_L0.png": "d9057761e61b2c7b86a3e231692f08e89ad68826f1c7952d45afc6a480d90b9a",
        "slices/height_L0.exr": "07b1c428ad731da98dec218f2391981d30c32b8001680936fb2163a60c70b931",
    },
}


def _digests(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def fixture_zone():
    zone = load_zone(FIXTURE / "street")
    return zone, load_lighting(zone, "noon")


def fixture_jobs(product: str) -> list[dict]:
    zone, lighting = fixture_zone()
    jobs = plan_jobs(zone, lighting if product == "irradiance" else None, (product,), "preview")
    listed = {json.loads(line)["job_id"] for line in (FIXTURE / "jobs.jsonl").read_text().splitlines()}
    assert {j["job_id"] for j in jobs} <= listed  # the fixture's tiles are this plan's
    return jobs


@pytest.mark.parametrize("product", ["irradiance", "ao", "height"])
def test_write_outputs_gives_the_pinned_textures_and_slices(tmp_path, product):
    zone, lighting = fixture_zone()
    write_outputs(zone, lighting, (product,), "preview", fixture_jobs(product), FIXTURE / "tiles", tmp_path)
    got = _digests(tmp_path)
    assert {k: got.get(k) for k in PINNED_SHA256[product]} == PINNED_SHA256[product]

#: the matplotlib previews at 5ba8248: BAKEFARM_PREVIEWS=matplotlib (the benchmarks' baseline) keeps them
PINNED_MATPLOTLIB_PREVIEWS = {
    "irradiance": {
        "previews/irradiance_contact.png": "f53dc3e2758d78a535a2767aaeeaea0c4d690ac05e35f2ed6b362e80ab100773",
        "previews/irradiance_section.png": "40c2475e2f743a9b4d259426be113d41964d01a15f2708c20548df9f653b8b86",
    },
    "ao": {
        "previews/ao_contact.png": "ea59cab61b87211188f0c94574b762d59705e517b10c4066c88501a283d630f2",
        "previews/ao_section.png": "0a615138af8f5b382418059f0bd3c9a4a86571368bf4776b57cdf9e1b820648c",
    },
    "height": {
        "previews/height_contact.png": "2e81f0b2368dd6f904afc71bc84a39bab973a2f200176f7a0f842484ecc1115f",
    },
}


@pytest.mark.parametrize("product", ["irradiance", "ao", "height"])
def test_the_matplotlib_renderer_still_draws_the_pinned_previews(tmp_path, monkeypatch, product):
    monkeypatch.setenv("BAKEFARM_PREVIEWS", "matplotlib")
    zone, lighting = fixture_zone()
    write_outputs(zone, lighting, (product,), "preview", fixture_jobs(product), FIXTURE / "tiles", tmp_path)
    got = _digests(tmp_path)
    want = PINNED_MATPLOTLIB_PREVIEWS[product]
    assert {k: got.get(k) for k in want} == want
