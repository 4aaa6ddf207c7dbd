"""All times of day of a zone in one pass (issue 13): ``bake_times`` bakes the irradiance of
every time of day of a tile in one pass of the worker, sharing the paths' closest-hit rays, and
each time's folder has the bytes a bake of that time alone writes: a sunny noon, a low sun, a
night lit by street lamps and an emissive sign, and an envmap sky; preview and final quality."""

from __future__ import annotations

import json

import numpy as np
import OpenImageIO as oiio
import pytest
from testkit import box, ground, merge, write_zone

from bakefarm.bake import bake, bake_times
from bakefarm.plan import join_times, plan_jobs, read_jobs
from bakefarm.zones import load_lighting, load_zone

TIMES = {
    "dawn": """\
[sun]
azimuth = 78.0
elevation = 8.0
irradiance = 350.0
color = [1.0, 0.62, 0.36]
angular_radius = 0.27

[sky]
type = "gradient"
zenith = [3.5, 4.6, 7.8]
horizon = [9.0, 6.6, 4.4]
ground = [1.4, 1.2, 1.0]
""",
    "night": """\
[sky]
type = "gradient"
zenith = [0.0005, 0.0007, 0.0015]
horizon = [0.004, 0.003, 0.002]
ground = [0.0005, 0.0005, 0.0005]

[[point_lights]]
position = [0.0, 4.0, 0.0]
color = [1.0, 0.72, 0.42]
power = 150.0

[[spot_lights]]
position = [6.0, 9.0, -4.0]
direction = [0.0, -1.0, 0.0]
color = [0.9, 0.95, 1.0]
power = 400.0
outer_angle = 55.0
inner_angle = 35.0
""",
    "sky": """\
[sky]
type = "envmap"
path = "lighting/sky.exr"
rotation = 0.4
""",
}


def _write_envmap(path):
    width, height = 64, 32
    px = np.full((height, width, 3), 0.05, np.float32)
    px[: height // 2] = (0.4, 0.6, 1.0)
    px[4:8, 12:16] = (2000.0, 1900.0, 1700.0)  # a small bright sun
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(width, height, 3, "float"))
    assert out.write_image(px)
    out.close()


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    root = tmp_path_factory.mktemp("times") / "street"
    city = merge(ground(200), box((-12, -1, -12), (-3, 14, 12)), box((3, -1, -10), (11, 7, 2)))
    sign = box((2.5, 2, 4), (3, 3, 6))
    write_zone(root, {"city": city, "sign": (*sign, (0.1, 0.1, 0.1), (1.0, 0.4, 0.1))}, resolution=16,
               samples=8, tile_size=8)
    for name, text in TIMES.items():
        (root / "lighting" / f"{name}.toml").write_text(text)
    _write_envmap(root / "lighting" / "sky.exr")
    return root


def _files(folder):
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.relative_to(folder).parts[0] != "tiles"}


def _tiles(folder):
    return {p.name: p.read_bytes() for p in sorted((folder / "tiles").glob("*.exr"))}


@pytest.mark.parametrize("quality", ["preview", "final"])
def test_each_time_of_one_pass_has_the_bytes_of_its_bake_alone(tmp_path, worker, street, quality):
    tods = ["noon", "dawn", "night", "sky"]
    products = "irradiance" if quality == "final" else "irradiance,ao,height"
    joint = bake_times(street, tods, tmp_path / "joint", quality=quality, products=products, worker=worker,
                       progress=False, threads=2, one_pass=True)
    assert list(joint) == tods
    run = read_jobs(tmp_path / "joint" / "times" / "jobs" / "jobs.jsonl")
    assert all(len(j["times"]) == 4 for j in run if j["product"] == "irradiance")  # one pass for the four
    assert sum(j["product"] != "irradiance" for j in run) == (0 if quality == "final" else 6 + 4)  # ao, height once
    for tod in tods:
        alone = tmp_path / "alone" / tod
        bake(street, tod, alone, quality=quality, products=products, worker=worker, progress=False, threads=2)
        got, want = _files(tmp_path / "joint" / tod), _files(alone)
        assert sorted(got) == sorted(want)
        assert [k for k in want if got[k] != want[k]] == [], tod
        assert _tiles(tmp_path / "joint" / tod) == _tiles(alone), tod
    # the times are not one another's copies
    noon = _files(tmp_path / "joint" / "noon")["slices/irradiance_L0.exr"]
    assert all(_files(tmp_path / "joint" / t)["slices/irradiance_L0.exr"] != noon for t in tods[1:])


def test_join_times_keeps_jobs_that_differ_apart(street):
    zone = load_zone(street)
    plans = [plan_jobs(zone, load_lighting(zone, t), "irradiance,ao") for t in ("noon", "night")]
    joined = join_times(plans)
    irr = [j for j in joined if j["product"] == "irradiance"]
    assert len(irr) == len(plans[0]) // 2 and all("lighting" not in j for j in irr)
    assert irr[0]["job_id"] == "street-times-irradiance-L0-T0_0"
    assert [t["job_id"] for t in irr[0]["times"]] == [f"street-{t}-irradiance-L0-T0_0" for t in ("noon", "night")]
    # settings that differ between the times: each keeps its own job
    plans[1][0] = {**plans[1][0], "settings": {**plans[1][0]["settings"], "max_bounces": 3}}
    ids = [j["job_id"] for j in join_times(plans)]
    assert "street-noon-irradiance-L0-T0_0" in ids and "street-night-irradiance-L0-T0_0" in ids
    assert json.dumps(join_times(plans[:1])) == json.dumps(plans[0])


def test_the_command_line_takes_several_times_of_day(tmp_path, worker, street, capsys):
    from bakefarm.cli import main

    out = tmp_path / "out"
    assert main(["bake", str(street), "--tod", "noon,night", "--out", str(out), "--products", "irradiance",
                 "--worker", str(worker), "--no-progress", "--threads", "2"]) == 0
    for tod in ("noon", "night"):
        assert json.loads((out / tod / "manifest.json").read_text())["tod"] == tod
        assert (out / tod / "slices" / "irradiance_L0.exr").is_file()
    assert "night: " in capsys.readouterr().out
