"""Each product's own samples at final quality (bakefarm.estimators.product_samples): what the
planned jobs carry, that a zone asking fewer gets fewer, that an explicit sample count holds for
every product, and that each product's slices and texture state its own count (as the farm's
one-product bake of it does). AO's own adaptive settings at final (FINAL_AO_SETTINGS): what its
jobs carry, level by level, and that the farm's key follows them."""

from __future__ import annotations

import json

import OpenImageIO as oiio
from zonekit import ZONE_TOML, make_zone

from bakefarm import estimators
from bakefarm.bake import bake, find_worker
from bakefarm.estimators import (
    AO_SETTINGS_KEY,
    FINAL_AO_SETTINGS,
    FINAL_LEVEL_FACTOR,
    FINAL_PRODUCT_SAMPLES,
    level_target,
    product_description,
    product_samples,
)
from bakefarm.farm.inputs import inputs_key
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
    # AO's texture states AO's own estimator settings, not irradiance's; the others leave them out
    ao = read_description(res.textures["ao"])["settings"]
    want_ao = product_description("ao", "final", zone.num_levels)
    assert {k: ao[k] for k in want_ao} == want_ao
    assert want_ao["level_targets"][0] == FINAL_AO_SETTINGS["target_rel_error"]
    irradiance = read_description(res.textures["irradiance"])["settings"]
    assert irradiance["target_rel_error"] != ao["target_rel_error"] and "error_batches" not in irradiance
    assert AO_SETTINGS_KEY not in irradiance and AO_SETTINGS_KEY not in ao
    assert AO_SETTINGS_KEY not in read_description(res.textures["height"])["settings"]


def test_final_ao_jobs_carry_their_own_adaptive_settings(tmp_path):
    zone = load_zone(_zone(tmp_path, 4096))
    jobs = plan_jobs(zone, load_lighting(zone, "noon"), "irradiance,ao,height", "final")
    ao = [j for j in jobs if j["product"] == "ao"]
    assert {j["level"] for j in ao} == set(range(zone.num_levels))
    for j in ao:
        target = level_target(FINAL_AO_SETTINGS["target_rel_error"], FINAL_LEVEL_FACTOR, j["level"])
        assert j["settings"] == {**zone.bake.to_job(), **FINAL_AO_SETTINGS, "target_rel_error": target}
    # one error batch and a target from 64 samples, at most AO's own samples (the docstring's chart)
    assert FINAL_AO_SETTINGS == {"target_rel_error": 0.06, "min_samples": 64, "error_batches": 1}
    assert {j["samples"] for j in ao} == {FINAL_PRODUCT_SAMPLES["ao"]}
    # height has none of them, irradiance its own; preview plain samples for every product
    assert all(j["settings"] == zone.bake.to_job() for j in jobs if j["product"] == "height")
    assert all("error_batches" not in j["settings"] for j in jobs if j["product"] == "irradiance")
    preview = plan_jobs(zone, load_lighting(zone, "noon"), "ao,height", "preview")
    assert all(j["settings"] == zone.bake.to_job() for j in preview)


def test_the_farm_key_of_ao_follows_its_final_settings(tmp_path, monkeypatch):
    """A change of AO's final settings changes AO's key (a farm never reuses a texture baked
    with the old ones) and no other product's."""
    zone = load_zone(_zone(tmp_path, 4096))
    lighting = load_lighting(zone, "noon")
    before = {p: inputs_key(zone, lighting if p == "irradiance" else None, p, quality="final", samples=None)
              for p in ("irradiance", "ao", "height")}
    monkeypatch.setitem(estimators.FINAL_AO_SETTINGS, "target_rel_error", 0.05)
    after = {p: inputs_key(zone, lighting if p == "irradiance" else None, p, quality="final", samples=None)
             for p in ("irradiance", "ao", "height")}
    assert after["ao"] != before["ao"]
    assert after["irradiance"] == before["irradiance"] and after["height"] == before["height"]
