"""Each product's own samples at final quality (bakefarm.estimators.product_samples): what the
planned jobs carry, that a zone asking fewer gets fewer, that an explicit sample count holds for
every product, and that each product's slices and texture state its own count (as the farm's
one-product bake of it does)."""

from __future__ import annotations

import json

import OpenImageIO as oiio
from zonekit import ZONE_TOML, make_zone

from bakefarm.bake import bake, find_worker
from bakefarm.estimators import FINAL_PRODUCT_SAMPLES, product_samples
from bakefarm.plan import plan_jobs
from bakefarm.texture import read_description
from bakefarm.zones import load_lighting, load_zone


def _zone(tmp_path, final_samples: int):
    return make_zone(tmp_path, zone_toml=ZONE_TOML.replace("[quality.final]\nsamples = 64",
                                                          f"[quality.final]\nsamples = {final_samples}"))


def _samples(jobs) -> dict[str, set[int]]:
    out: dict[str, set[int]] = {}
    for j in jobs:
        out.setdefault(j["product"], set()).add(j["samples"])
    return out


def test_final_gives_each_product_its_own_samples(tmp_path):
    zone = load_zone(_zone(tmp_path, 4096))
    jobs = plan_jobs(zone, load_lighting(zone, "noon"), "irradiance,ao,height", "final")
    assert _samples(jobs) == {"irradiance": {4096}, "ao": {min(4096, FINAL_PRODUCT_SAMPLES["ao"])},
                              "height": {min(4096, FINAL_PRODUCT_SAMPLES["height"])}}
    assert FINAL_PRODUCT_SAMPLES["height"] < 4096  # the height map needs far fewer (the docstring's chart)
    # preview: every product the quality's samples
    assert _samples(plan_jobs(zone, load_lighting(zone, "noon"), "irradiance,ao,height", "preview")) == {
        "irradiance": {4}, "ao": {4}, "height": {4}}
    # an explicit count is for every product
    assert _samples(plan_jobs(zone, load_lighting(zone, "noon"), "irradiance,ao,height", "final", samples=300)) == {
        "irradiance": {300}, "ao": {300}, "height": {300}}


def test_a_zone_asking_fewer_samples_gets_fewer_for_every_product(tmp_path):
    few = min(FINAL_PRODUCT_SAMPLES.values()) // 2
    zone = load_zone(_zone(tmp_path, few))
    jobs = plan_jobs(zone, load_lighting(zone, "noon"), "irradiance,ao,height", "final")
    assert _samples(jobs) == {"irradiance": {few}, "ao": {few}, "height": {few}}
    assert product_samples("height", "final", few) == few
    assert product_samples("irradiance", "final", 10**6) == 10**6


def test_slices_and_textures_state_each_products_own_samples(tmp_path):
    zone_dir = _zone(tmp_path, 2 * FINAL_PRODUCT_SAMPLES["height"])
    zone = load_zone(zone_dir)
    want = {p: product_samples(p, "final", zone.samples("final")) for p in ("irradiance", "ao", "height")}
    assert want["height"] < want["irradiance"]
    res = bake(zone_dir, "noon", tmp_path / "out", quality="final", threads=2, worker=find_worker(), progress=False)
    for p in res.slices:
        product = p.name.split("_L")[0]
        spec = oiio.ImageInput.open(str(p)).spec()
        assert int(spec.getattribute("bakefarm:samples")) == want[product], p.name
    for product, tex in res.textures.items():
        assert read_description(tex)["samples"] == want[product], product
    # a bake of the height map alone (the farm's one-product bake) describes it the same way
    alone = bake(zone_dir, None, tmp_path / "height", quality="final", products="height", threads=2,
                 worker=find_worker(), progress=False)
    assert read_description(alone.textures["height"]) == read_description(res.textures["height"])
    assert json.loads(alone.manifest.read_text())["samples"] == want["height"]
