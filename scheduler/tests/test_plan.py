"""plan.py: products -> levels -> tiles -> job documents (docs/job-format.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml
import zonekit

from bakefarm.farm.submit import to_protocol
from bakefarm.plan import group_jobs, job_id, parse_products, plan_jobs, read_jobs, tiles_for, write_jobs
from bakefarm.zones import load_lighting, load_zone

REPO = Path(__file__).resolve().parents[2]


def leased_job_validator() -> jsonschema.Draft202012Validator:
    """The job document's schema, as the protocol defines it once: services/openapi.yaml."""
    spec = yaml.safe_load((REPO / "services" / "openapi.yaml").read_text(encoding="utf-8"))
    root = {**spec["components"]["schemas"]["LeasePublic"]["properties"]["job"], "components": spec["components"]}
    return jsonschema.Draft202012Validator(root)


@pytest.fixture
def zone_and_light(tmp_path):
    z = load_zone(zonekit.make_zone(tmp_path))
    return z, load_lighting(z, "noon")


def test_tiles_row_major_and_cover():
    tiles = tiles_for(32, 16)
    assert [(t["tx"], t["ty"], t["x"], t["y"]) for t in tiles] == [
        (0, 0, 0, 0), (1, 0, 16, 0), (0, 1, 0, 16), (1, 1, 16, 16)]
    assert all(t["width"] == t["height"] == 16 for t in tiles)
    assert tiles_for(8, 16) == [{"x": 0, "y": 0, "width": 8, "height": 8, "tx": 0, "ty": 0}]


@pytest.mark.parametrize("size,tile", [(32, 12), (64, 64), (64, 1), (512, 128), (16, 7)])
def test_tiles_cover_exactly_once(size, tile):
    cover = np.zeros((size, size), int)
    for t in tiles_for(size, tile):
        assert t["width"] <= tile and t["height"] <= tile
        cover[t["y"]:t["y"] + t["height"], t["x"]:t["x"] + t["width"]] += 1
    assert (cover == 1).all()


def test_plan_products_levels_tiles(zone_and_light):
    z, L = zone_and_light
    jobs = plan_jobs(z, L, ["irradiance", "ao", "height"], "preview")
    groups = group_jobs(jobs)
    # 32 texels at L0 with tile_size 16 -> 4 tiles; L1 (16) and L2 (8) fit in one tile
    assert {k: len(v) for k, v in groups.items()} == {
        ("irradiance", 0): 4, ("irradiance", 1): 1, ("irradiance", 2): 1,
        ("ao", 0): 4, ("ao", 1): 1, ("ao", 2): 1,
        ("height", 0): 4,
    }
    assert list(groups) == [("irradiance", 0), ("irradiance", 1), ("irradiance", 2),
                            ("ao", 0), ("ao", 1), ("ao", 2), ("height", 0)]
    ids = [j["job_id"] for j in jobs]
    assert len(set(ids)) == len(ids)
    assert ids[:4] == ["harbour-noon-irradiance-L0-T0_0", "harbour-noon-irradiance-L0-T1_0",
                       "harbour-noon-irradiance-L0-T0_1", "harbour-noon-irradiance-L0-T1_1"]
    assert "harbour-geom-ao-L2-T0_0" in ids and "harbour-geom-height-L0-T1_1" in ids
    leased = leased_job_validator()
    for j in jobs:
        leased.validate(to_protocol(j, z, L))  # what a worker leases
        assert ("lighting" in j) == (j["product"] == "irradiance")
        assert j["samples"] == 4 and j["seed"] == 7
        irradiance_defaults = {"lights_by_contribution": True, "emitters_by_contribution": True,  # IRRADIANCE_DEFAULTS
                               "light_connections": True, "connected_vertices": 3}
        own = irradiance_defaults if j["product"] == "irradiance" else {}
        assert j["settings"] == {"max_bounces": 16, "include_direct": False, "ao_radius": 5.0, **own}
        size = 32 >> j["level"]
        t = j["tile"]
        assert t["x"] + t["width"] <= size and t["y"] + t["height"] <= size
        assert Path(j["zone"]["geometry"][0]["path"]).is_absolute()


def test_plan_is_deterministic(zone_and_light, tmp_path):
    z, L = zone_and_light
    a = plan_jobs(z, L, "irradiance,ao,height", "final")
    b = plan_jobs(z, L, "height,ao,irradiance", "final")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert all(j["samples"] == 64 for j in a)
    p1 = write_jobs(a, tmp_path / "a" / "jobs.jsonl")
    p2 = write_jobs(b, tmp_path / "b" / "jobs.jsonl")
    assert p1.read_bytes() == p2.read_bytes()
    assert read_jobs(p1) == a
    assert len(p1.read_text().splitlines()) == len(a)


def test_plan_geometry_products_without_lighting(zone_and_light, tmp_path):
    z, _ = zone_and_light
    jobs = plan_jobs(z, None, ["ao", "height"], "preview", tmp_path, samples=9)
    assert all(j["samples"] == 9 for j in jobs)
    assert all("-geom-" in j["job_id"] for j in jobs)
    assert (tmp_path / "jobs" / "jobs.jsonl").is_file()
    with pytest.raises(ValueError, match="lighting"):
        plan_jobs(z, None, ["irradiance"], "preview")


def test_geometry_jobs_shared_across_times_of_day(zone_and_light):
    z, noon = zone_and_light
    dusk = load_lighting(z, "dusk")
    a = {j["job_id"]: j for j in plan_jobs(z, noon, ["ao"], "preview")}
    b = {j["job_id"]: j for j in plan_jobs(z, dusk, ["ao"], "preview")}
    assert a == b


def test_big_level_tiling(tmp_path):
    toml = zonekit.ZONE_TOML.replace("resolution = 32", "resolution = 512").replace("tile_size = 16", "tile_size = 128")
    z = load_zone(zonekit.make_zone(tmp_path, zone_toml=toml))
    groups = group_jobs(plan_jobs(z, None, ["ao"], "preview"))
    assert len(groups[("ao", 0)]) == 16 and len(groups[("ao", 1)]) == 4 and len(groups[("ao", 2)]) == 1
    assert groups[("ao", 0)][5]["job_id"] == "harbour-geom-ao-L0-T1_1"
    assert groups[("ao", 0)][5]["tile"] == {"x": 128, "y": 128, "width": 128, "height": 128}


def test_job_lighting_block_physical(zone_and_light):
    z, L = zone_and_light
    (j,) = [j for j in plan_jobs(z, L, ["irradiance"], "preview") if j["level"] == 2]
    sun = j["lighting"]["sun"]
    assert math.isclose(sum(c * c for c in sun["direction"]), 1.0)
    assert sun["direction"][1] == pytest.approx(math.sin(math.radians(35)))


def test_parse_products():
    assert parse_products("ao, irradiance") == ("irradiance", "ao")
    with pytest.raises(ValueError, match="unknown product"):
        parse_products("irradiance,light")
    with pytest.raises(ValueError):
        parse_products("")
    assert job_id("z", "noon", "height", 0, 1, 2) == "z-geom-height-L0-T1_2"


@pytest.mark.parametrize("resolution,tile", [(32, 16), (32, 8), (64, 32), (64, 64), (128, 8)])
def test_count_jobs_is_the_planned_count(tmp_path, resolution, tile):
    from bakefarm.plan import count_jobs

    toml = zonekit.ZONE_TOML.replace("resolution = 32", f"resolution = {resolution}").replace(
        "tile_size = 16", f"tile_size = {tile}")
    zone = load_zone(zonekit.make_zone(tmp_path, zone_toml=toml))
    light = load_lighting(zone, "noon")
    for products in (("irradiance",), ("ao",), ("height",), ("irradiance", "ao", "height")):
        assert count_jobs(zone, products) == len(plan_jobs(zone, light, products))


def test_work_per_bake_is_bounded_before_planning(tmp_path):
    """issue 9 row 5: resolution 512 with tile_size 1 made 349,504 jobs.  Now the zone is
    refused by arithmetic, naming the field, with the count, the limit and a tile size that fits."""
    from bakefarm.zones import AssetError

    base = zonekit.ZONE_TOML.replace("resolution = 32", "resolution = 512")
    with pytest.raises(AssetError) as e:
        load_zone(zonekit.make_zone(tmp_path / "a", zone_toml=base.replace("tile_size = 16", "tile_size = 1")))
    assert e.value.field == "bake.tile_size" and "smaller than 8" in str(e.value)
    zdir = zonekit.make_zone(tmp_path / "b", zone_toml=base.replace("tile_size = 16", "tile_size = 8"))
    zone = load_zone(zdir)  # 4096 + 1024 + 256 ... jobs: allowed by default
    with pytest.raises(AssetError) as e:
        load_zone(zdir, max_jobs=1000)
    assert e.value.field == "bake.tile_size", e.value
    assert "more than the 1,000 one bake may have: use tile_size >= " in str(e.value), e.value
    with pytest.raises(ValueError, match="more than the 10 one bake may have"):
        plan_jobs(zone, None, ("ao",), max_jobs=10)


def test_validate_cli_names_the_job_limit(tmp_path, capsys):
    from bakefarm.cli import main

    toml = zonekit.ZONE_TOML.replace("resolution = 32", "resolution = 8192").replace(
        "tile_size = 16", "tile_size = 16")
    zdir = zonekit.make_zone(tmp_path, zone_toml=toml)
    code = main(["validate", str(zdir)])
    err = capsys.readouterr().err
    assert code != 0 and "bake.tile_size" in err and "one bake may have" in err, err
