"""The farm's tiling (bakefarm.farm.tiling): the tile size chosen from the zone and the fleet, the
jobs handed out longest first, and assembly planning the bake again at the size it was cut at.

Deterministic and exact: the choice is the same for the same zone and fleet, the chosen tiles
cover every level exactly once, stay within the zone's tile size, MIN_TILE_SIZE and the job
limit, and a bake cut for the fleet by real workers is byte-identical to ``bakefarm bake`` of the
zone's own tiling."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from farmkit import BAKEFARM, ThreadServer, make_settings, make_zone, submit_zone, wait_bake, wait_until
from farmkit import stop_process as stop

from bakefarm.farm import tiling
from bakefarm.farm.submit import BakeSpec, plan_bake, prepare
from bakefarm.farm.tiling import Fleet, choose_tile_size, fleet_of, order_jobs, planned_tile_size
from bakefarm.farm_cli import zone_files
from bakefarm.plan import levels_for
from bakefarm.queue.db import make_engine, migrate
from bakefarm.queue.machine import Farm
from bakefarm.store import LocalStore
from bakefarm.zones import MIN_TILE_SIZE, load_lighting, load_zone

PRODUCTS = ("irradiance", "ao", "height")


@pytest.fixture
def zone512(tmp_path) -> Path:
    """A 512-texel zone of 2 levels cut at 128 (its geometry does not matter to the choice)."""
    return make_zone(tmp_path / "assets", resolution=512, tile=128)


def _cover(zone, jobs: list[dict]) -> None:
    """Every texel of every level the product is baked at lies in exactly one job's tile."""
    for product in {j["product"] for j in jobs}:
        for k in levels_for(zone, product):
            s = zone.level_size(k)
            hits = np.zeros((s, s), np.int32)
            for j in (j for j in jobs if j["product"] == product and j["level"] == k):
                t = j["tile"]
                hits[t["y"] : t["y"] + t["height"], t["x"] : t["x"] + t["width"]] += 1
            assert (hits == 1).all(), (product, k, "tiles overlap or leave a gap")


def test_no_fleet_or_one_worker_keeps_the_zone_tile_size(zone512):
    zone = load_zone(zone512)
    for fleet in (None, Fleet(0), Fleet(1), Fleet(1, threads=8)):
        for product in PRODUCTS:
            assert choose_tile_size(zone, product, 256, fleet) == 128, (fleet, product)


def test_the_choice_is_deterministic_within_limits_and_shrinks_with_the_fleet(zone512):
    zone = load_zone(zone512)
    for product in PRODUCTS:
        chosen = [choose_tile_size(zone, product, 256, Fleet(w)) for w in (1, 2, 4, 16, 64, 256)]
        assert chosen == [choose_tile_size(zone, product, 256, Fleet(w)) for w in (1, 2, 4, 16, 64, 256)]
        assert all(MIN_TILE_SIZE <= t <= 128 for t in chosen), chosen
        assert chosen == sorted(chosen, reverse=True), (product, "more workers never get larger tiles", chosen)
        assert chosen[-1] < 128, (product, "a large fleet on a final bake gets smaller tiles", chosen)
    # cheap jobs (preview samples) on a small zone: the fixed cost per job decides, large tiles stay
    small = load_zone(make_zone(zone512.parent / "small", resolution=64, tile=32))
    assert all(choose_tile_size(small, p, 4, Fleet(64)) == 32 for p in PRODUCTS)


def test_the_job_limit_bounds_the_choice(zone512):
    zone = load_zone(zone512)
    free = choose_tile_size(zone, "irradiance", 256, Fleet(1000))
    assert free < 64
    n_free = len(plan_bake(zone512, "noon", "irradiance", "final", None, tile_size=free)[2])
    bounded = choose_tile_size(zone, "irradiance", 256, Fleet(1000), max_jobs=n_free - 1)
    assert bounded > free
    assert len(plan_bake(zone512, "noon", "irradiance", "final", None, tile_size=bounded)[2]) <= n_free - 1


def test_every_candidate_covers_the_zone_exactly_and_is_recovered_from_its_jobs(tmp_path):
    # 128 texels cut at 48: it and its halvings 24, 12 leave partial tiles at the edges
    zdir = make_zone(tmp_path / "assets", resolution=128, tile=48)
    zone = load_zone(zdir)
    assert tiling.candidate_sizes(zone) == [48, 24, 12]
    for tile in tiling.candidate_sizes(zone):
        for product in PRODUCTS:
            z, _, jobs = plan_bake(zdir, "noon", product, "final", None, tile_size=tile)
            assert z.bake.tile_size == tile
            _cover(zone, jobs)
            assert len({j["job_id"] for j in jobs}) == len(jobs)
            assert planned_tile_size(jobs) == tile
            rows = [{"tile_w": j["tile"]["width"], "tile_h": j["tile"]["height"]} for j in jobs]
            assert planned_tile_size(rows) == tile
            # assembly plans the bake again at that size: the same jobs
            again = plan_bake(zdir, "noon", product, "final", None, tile_size=planned_tile_size(rows))[2]
            assert again == jobs


def test_jobs_are_handed_out_longest_first_ties_in_planned_order(tmp_path):
    zdir = make_zone(tmp_path / "assets", resolution=128, tile=96)  # 96 and 32 a side on L0, 64 on L1
    _, _, jobs = plan_bake(zdir, "noon", "irradiance", "final", None)
    ordered = order_jobs(jobs)
    assert sorted(j["job_id"] for j in ordered) == sorted(j["job_id"] for j in jobs)
    texels = [j["tile"]["width"] * j["tile"]["height"] for j in ordered]
    assert texels == sorted(texels, reverse=True)
    assert texels[0] == 96 * 96 and texels[-1] == 32 * 32
    assert ordered != jobs  # the 96x32 edge tiles of level 0 come after the 64x64 tile of level 1
    for n in set(texels):  # equal costs keep the planner's order
        same = [j["job_id"] for j in ordered if j["tile"]["width"] * j["tile"]["height"] == n]
        assert same == [j["job_id"] for j in jobs if j["tile"]["width"] * j["tile"]["height"] == n]


def test_fleet_of_counts_the_online_workers_and_their_median_threads(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'q.db'}")
    migrate(engine)
    farm = Farm(engine)
    assert fleet_of(farm) == Fleet(0, 1)
    ids = [farm.register_worker(f"w{i}", "host", "test", threads)[0] for i, threads in enumerate((1, 4, 4, 2))]
    assert fleet_of(farm) == Fleet(4, 4)
    farm.sign_off(ids[1])
    farm.sign_off(ids[2])
    assert fleet_of(farm) == Fleet(2, 2)
    engine.dispose()


def test_prepare_cuts_a_whole_zone_bake_for_the_fleet(tmp_path, zone512):
    store = LocalStore(tmp_path / "blobs")
    zone = load_zone(zone512)
    files = zone_files(zone, load_lighting(zone, "noon"))
    for f in files:
        store.put_file(f["file"])
    spec = BakeSpec(
        zone="plaza",
        product="irradiance",
        tod="noon",
        quality="final",
        samples=256,
        files=[{"path": f["path"], "sha256": f["sha256"]} for f in files],
    )
    own = prepare(store, tmp_path / "zones", spec)
    assert planned_tile_size(own.jobs) == 128 and len(own.jobs) == 16 + 4
    fleet = Fleet(64)
    cut = prepare(store, tmp_path / "zones", spec, fleet=fleet)
    tile = choose_tile_size(zone, "irradiance", 256, fleet)
    assert tile < 128 and planned_tile_size(cut.jobs) == tile
    assert cut.key == own.key  # tiling changes no bit: the same inputs key
    _cover(zone, cut.jobs)
    assert cut.jobs == order_jobs(cut.jobs)


def test_a_bake_cut_for_two_real_workers_equals_the_local_bake(tmp_path, monkeypatch, worker):
    """With the fixed cost per job taken as nothing, the farm cuts a 32-texel zone of 16-texel
    tiles smaller for its two workers; streamed and assembled at that size, every slice and
    texture equals ``bakefarm bake`` of the zone's own 16-texel tiles."""
    zdir = make_zone(tmp_path / "assets", resolution=32, tile=16)
    local = tmp_path / "local"
    subprocess.run(
        [
            BAKEFARM,
            "bake",
            str(zdir),
            "--tod",
            "noon",
            "--out",
            str(local),
            "--threads",
            "2",
            "--no-progress",
            "--worker",
            str(worker),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    monkeypatch.setattr(tiling, "JOB_OVERHEAD_S", 0.0)
    monkeypatch.setattr(tiling, "SAMPLE_SECONDS", {p: 1.0 for p in PRODUCTS})
    zone = load_zone(zdir)
    cut = {p: choose_tile_size(zone, p, zone.samples("preview"), Fleet(2)) for p in PRODUCTS}
    assert all(t < 16 for t in cut.values()), cut
    farm = ThreadServer(make_settings(tmp_path, f"sqlite:///{tmp_path / 'farm.db'}", heartbeat_interval_s=1.0))
    env = {"BAKEFARM_WORKER_TOKEN": "worker-secret-0123", "BAKEFARM_WORKER": str(worker), "PATH": "/usr/bin:/bin"}
    (tmp_path / "cache").mkdir()
    workers = subprocess.Popen(
        [
            BAKEFARM,
            "worker",
            "--count",
            "2",
            "--server",
            farm.url,
            "--nice",
            "0",
            "--",
            "--cache",
            str(tmp_path / "cache"),
            "--threads",
            "1",
            "--wait",
            "2",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=open(tmp_path / "workers.log", "wb"),
    )
    try:
        wait_until(
            lambda: sum(w["online"] for w in httpx.get(farm.url + "/api/v1/workers").json()) == 2,
            30,
            "two workers online",
        )
        bakes = submit_zone(farm.url, zdir, "noon", PRODUCTS)
        for b in bakes:
            d = wait_bake(farm.url, b["bake_id"], timeout=120)
            assert d["state"] == "done", d["message"]
            jobs = d["jobs_detail"]
            assert {j["width"] for j in jobs if j["level"] == 0} == {cut[b["product"]]}, "cut for the fleet"
            result = Path(d["result_dir"])
            slices = sorted(p.name for p in (local / "slices").glob(f"{b['product']}_L*.exr"))
            assert slices and all(
                (result / "slices" / n).read_bytes() == (local / "slices" / n).read_bytes() for n in slices
            ), b["product"]
            tex = f"{b['product']}.exr"
            assert (result / tex).read_bytes() == (local / tex).read_bytes(), tex
    finally:
        stop(workers)
        time.sleep(0.1)
        farm.stop()
