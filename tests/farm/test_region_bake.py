"""Region bakes on the real farm: a bare asset repository whose zone the farm's watcher baked and
checked in (the base commit), an artist's clone where a building moved (not committed), a real
uvicorn scheduler with the watcher (SQLite), two real C++ workers (``bakefarm-worker run``).

A region bake of the edited zone against the base commit must be, for every product and level,
the checked-in texture's texels outside the region's footprint and the texels of a full farm
bake of the edited zone inside it, bit for bit -- and run fewer jobs than that full bake.  A
tiny zone (32 texels, 3 levels, tiles of 8, 4 samples) keeps it fast.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scheduler" / "tests"))

import vcskit  # noqa: E402
from farmkit import (  # noqa: E402
    NOON,
    WORKER_TOKEN,
    ThreadServer,
    _glb,
    make_settings,
    stop_process,
    submitter,
    wait_bake,
    wait_until,
)
from vcskit import git  # noqa: E402

from bakefarm.farm import region_plan  # noqa: E402
from bakefarm.farm.region import footprint  # noqa: E402
from bakefarm.farm.region_assemble import GROWTH_REF  # noqa: E402
from bakefarm.farm_cli import bake_request, download_outputs, upload_inputs, zone_files  # noqa: E402
from bakefarm.texture import TEXTURE_NAMES, read_texture_levels  # noqa: E402
from bakefarm.zones import load_lighting, load_zone  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
BOUNDS = (-32.0, -32.0, 32.0, 32.0)
ZONE_TOML = """\
resolution = 32
levels = [1.0, 4.0, 8.0]
geometry = ["geometry/city.glb"]

[bounds]
x0 = -32.0
z0 = -32.0
x1 = 32.0
z1 = 32.0

[bake]
seed = 5
ao_radius = 4.0
max_bounces = 3
tile_size = 8

[quality.preview]
samples = 4

[quality.final]
samples = 8
"""
REGION = (3.5, 3.5, 10.0, 10.0)  # the moved building's corner and the ground's east edge (x = 8)
REGION_GROWS = (3.5, 3.5, 8.0, 8.0)  # with no fill margin its first support is one L0 tile: too small
PRODUCTS = ("irradiance", "ao", "height")


def _worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


def write_city(zone: Path, building: tuple[float, float, float, float]) -> None:
    """Ground from x = -32 to 8 (east of it nothing: the height map's no-hit) and one closed
    box building (x0, z0, x1, z1), 10 m tall, standing 1 m into the ground."""
    g = [(-32, 0, -32), (8, 0, -32), (8, 0, 32), (-32, 0, 32)]
    gi = [0, 2, 1, 0, 3, 2]
    x0, z0, x1, z1 = building
    y0, y1 = -1.0, 9.0
    p = [(x0, y0, z0), (x1, y0, z0), (x1, y1, z0), (x0, y1, z0), (x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)]
    i = [0, 3, 2, 0, 2, 1, 4, 5, 6, 4, 6, 7, 0, 4, 7, 0, 7, 3, 1, 2, 6, 1, 6, 5, 0, 1, 5, 0, 5, 4, 3, 7, 6, 3, 6, 2]
    _glb(zone / "geometry" / "city.glb", g + p, gi + [k + 4 for k in i])


class RegionFarm:
    def __init__(self, tmp: Path):
        from bakefarm.vcs.config import VcsConfig

        self.tmp = tmp
        self.remote = tmp / "remote.git"
        git(tmp, "init", "-q", "--bare", "-b", "main", str(self.remote))
        self.work = tmp / "work"
        git(tmp, "clone", "-q", str(self.remote), str(self.work))
        self.zone = self.work / "zones" / "plaza"
        (self.zone / "lighting").mkdir(parents=True)
        (self.zone / "zone.toml").write_text(ZONE_TOML)
        (self.zone / "lighting" / "noon.toml").write_text(NOON)
        write_city(self.zone, (-24.0, -24.0, -14.0, -14.0))
        vcskit.commit_all(self.work, "plaza")
        vcs = VcsConfig.for_data_dir(tmp / "farm", "file://" + str(self.remote), author_name=vcskit.FARM_NAME,
                                     author_email=vcskit.FARM_EMAIL, samples=4, poll_interval_s=3600)
        self.server = ThreadServer(make_settings(tmp, f"sqlite:///{tmp / 'farm.db'}", heartbeat_interval_s=0.5),
                                   vcs)
        self.workers = [subprocess.Popen(
            [str(_worker_exe()), "run", "--server", self.server.url, "--token", WORKER_TOKEN, "--name", f"w{i}",
             "--cache", str(tmp / f"cache{i}"), "--threads", "1", "--wait", "1", "--backoff-max", "1"],
            stdout=open(tmp / f"w{i}.log", "ab"), stderr=subprocess.STDOUT) for i in range(2)]
        self.client = submitter(self.server.url)

    def wait_checked_in(self, timeout: float = 600.0) -> str:
        """The farm's first check-in of the zone (the watcher bakes every product at start)."""
        def landed():
            log = vcskit.log(self.remote)
            return len(log) >= 2 and vcskit.FARM_EMAIL in log[0]
        wait_until(landed, timeout, "the farm's check-in")
        return git(self.remote, "rev-parse", "main")

    def submit(self, product: str, region=None, base=None, force=False, expect=(200, 201)) -> dict:
        zone = load_zone(self.zone)
        lighting = load_lighting(zone, "noon") if product == "irradiance" else None
        files = zone_files(zone, lighting)
        upload_inputs(self.client, files)
        extra = {} if region is None else {"region": list(region), "base_commit": base}
        r = self.client.post("/bakes", json=bake_request("plaza", "noon", product, files, force=force, **extra))
        assert r.status_code in expect, r.text
        return r.json()

    def done(self, bake_id: str) -> dict:
        b = wait_bake(self.server.url, bake_id, timeout=600)
        assert b["state"] == "done", b
        return self.client.get(f"/bakes/{bake_id}").json()

    def growth_bakes(self, bake_id: str) -> list[dict]:
        return [b for b in self.client.get("/bakes", params={"limit": 1000}).json()
                if b["source_ref"] == GROWTH_REF + bake_id]

    def close(self):
        self.client.close()
        for p in self.workers:
            stop_process(p, 20)
        self.server.stop()


@pytest.fixture(scope="module")
def rf(tmp_path_factory):
    exe = _worker_exe()
    if not exe.exists() or subprocess.run([str(exe), "run", "--help"], capture_output=True).returncode != 0:
        pytest.fail(f"{exe} is missing or has no 'run' command (run make build)")
    f = RegionFarm(tmp_path_factory.mktemp("regionfarm"))
    try:
        f.base = f.wait_checked_in()
        vcskit.pull(f.work)
        write_city(f.zone, (-4.0, -4.0, 6.0, 6.0))  # the artist moves the building (not committed)
        yield f
    finally:
        f.close()


def _levels(path: Path) -> tuple[list[np.ndarray], dict]:
    levels, desc, _ = read_texture_levels(path)
    return [np.ascontiguousarray(lv, np.float32) for lv in levels], desc


def _base_texture(rf, product: str, dest: Path) -> Path:
    name = f"baked/plaza/noon/{TEXTURE_NAMES[product]}" if product == "irradiance" else \
        f"baked/plaza/{TEXTURE_NAMES[product]}"
    data = subprocess.run(["git", "-C", str(rf.remote), "show", f"{rf.base}:{name}"], capture_output=True,
                          check=True).stdout
    dest.write_bytes(data)
    return dest


def _compare(product: str, region_tex: Path, full_tex: Path, base_tex: Path, region) -> dict:
    """Bit-for-bit: footprint texels == the full bake's, every other texel (and the padding
    levels) == the checked-in texture's.  Returns the per-level texel counts."""
    got, desc = _levels(region_tex)
    full, full_desc = _levels(full_tex)
    base, _ = _levels(base_tex)
    assert len(got) == len(base) == len(full)
    preview = desc["preview"]
    n = 1 if product == "height" else 3
    counts = {}
    for k in range(len(got)):
        bits, fbits, bbits = got[k].view(np.uint32), full[k].view(np.uint32), base[k].view(np.uint32)
        if k >= n:  # padding levels: the base texture's, never sampled
            assert np.array_equal(bits, bbits), (product, k)
            continue
        s = got[k].shape[0]
        fp = footprint(BOUNDS, s, region)
        assert preview["footprint"][k] == {"level": k, **fp.to_json()}
        inside = np.zeros((s, s), bool)
        inside[fp.y0:fp.y1, fp.x0:fp.x1] = True
        assert np.array_equal(bits[inside], fbits[inside]), (product, k, "inside differs from the full bake")
        assert np.array_equal(bits[~inside], bbits[~inside]), (product, k, "outside differs from the base")
        changed = int(np.count_nonzero((fbits != bbits).any(axis=-1) & inside))
        counts[k] = (int(inside.sum()), changed)
    # the description is the full bake's, plus the preview block
    assert {k: v for k, v in desc.items() if k != "preview"} == full_desc
    assert preview["region"] == list(region) and preview["quality"] == "preview"
    return counts


def test_region_bakes_equal_the_full_bake_inside_and_the_checked_in_texture_outside(rf, tmp_path, monkeypatch,
                                                                                   capsys):
    # region bakes first (nothing to adopt from a full bake yet, so every job they need runs)
    region_bakes = {p: rf.submit(p, REGION, rf.base) for p in PRODUCTS}
    assert all(b["region"] == list(REGION) and b["base_commit"] == rf.base for b in region_bakes.values())
    monkeypatch.setattr(region_plan, "SUPPORT_MARGIN", 0)  # the first support too small: the farm grows it
    grows = rf.submit("irradiance", REGION_GROWS, rf.base)
    monkeypatch.undo()
    region_done = {p: rf.done(b["bake_id"]) for p, b in region_bakes.items()}
    grows_done = rf.done(grows["bake_id"])
    full_bakes = {p: rf.submit(p) for p in PRODUCTS}
    full_done = {p: rf.done(b["bake_id"]) for p, b in full_bakes.items()}
    for p in PRODUCTS:  # a region bake's key differs from the full bake's: never deduplicated into it
        assert not full_bakes[p]["deduplicated"] and full_bakes[p]["bake_id"] != region_bakes[p]["bake_id"]

    lines = []
    for p in PRODUCTS:
        rdir, fdir = tmp_path / "region" / p, tmp_path / "full" / p
        download_outputs(rf.client, region_done[p], rdir)
        download_outputs(rf.client, full_done[p], fdir)
        name = TEXTURE_NAMES[p]
        assert sorted(o["path"] for o in region_done[p]["outputs"]) == sorted(
            ["manifest.json", name, f"previews/{p}_contact.png"] + ([] if p == "height" else
                                                                    [f"previews/{p}_section.png"]))
        counts = _compare(p, rdir / name, fdir / name, _base_texture(rf, p, tmp_path / f"base-{name}"), REGION)
        manifest = json.loads((rdir / "manifest.json").read_text())
        assert manifest["preview"]["base_commit"] == rf.base
        assert manifest["inputs"] == json.loads((fdir / "manifest.json").read_text())["inputs"]
        ran = region_done[p]["jobs"] + sum(g["jobs"] for g in rf.growth_bakes(region_bakes[p]["bake_id"]))
        assert ran < full_done[p]["jobs"], (p, ran, full_done[p]["jobs"])
        lines.append(f"{p}: region bake ran {ran} jobs, the full bake {full_done[p]['jobs']}; footprint texels "
                     f"(changed) per level {counts}")
        if p == "height":  # not filled: the no-hit texels east of the ground stay -10000 in the footprint
            got, _ = _levels(rdir / name)
            fp = footprint(BOUNDS, 32, REGION)
            assert (got[0][fp.y0:fp.y1, fp.x0:fp.x1, 0] == -10000.0).any()
        if p == "irradiance":  # somewhere in the footprint the moved building changed the light
            assert any(changed for _, changed in counts.values())

    # the too-small first support grew through a growth bake, and is exact all the same
    growth = rf.growth_bakes(grows["bake_id"])
    assert len(growth) >= 1 and all(g["state"] == "done" and g["jobs"] >= 1 for g in growth), growth
    gdir = tmp_path / "grows"
    download_outputs(rf.client, grows_done, gdir)
    _compare("irradiance", gdir / "irradiance.exr", tmp_path / "full" / "irradiance" / "irradiance.exr",
             tmp_path / "base-irradiance.exr", REGION_GROWS)
    lines.append(f"growth: first support {grows_done['jobs']} jobs, grown by "
                 f"{sum(g['jobs'] for g in growth)} in {len(growth)} growth bake(s)")

    # same inputs, same bytes: a forced second region bake writes identical files
    again = rf.done(rf.submit("irradiance", REGION, rf.base, force=True)["bake_id"])
    assert again["bake_id"] != region_done["irradiance"]["bake_id"]
    assert {o["path"]: o["sha256"] for o in again["outputs"]} == \
        {o["path"]: o["sha256"] for o in region_done["irradiance"]["outputs"]}
    # the same request without force is that bake (the key covers region and base commit)
    assert rf.submit("irradiance", REGION, rf.base)["deduplicated"]
    with capsys.disabled():
        print("\n" + "\n".join(lines))


def test_region_bake_refusals(rf, tmp_path):
    upload_inputs(rf.client, zone_files(load_zone(rf.zone), None))
    r = rf.client.post("/bakes", json=bake_request(
        "plaza", "noon", "ao", zone_files(load_zone(rf.zone), None), region=[40.0, 0.0, 60.0, 10.0],
        base_commit=rf.base))
    assert r.status_code == 422, r.text
    assert r.json()["field"] == "region"
    assert r.json()["detail"] == "region 40,0,60,10 is outside zone plaza's bounds -32,-32,32,32"
    unknown = "1234567890abcdef1234567890abcdef12345678"
    r = rf.client.post("/bakes", json=bake_request(
        "plaza", "noon", "ao", zone_files(load_zone(rf.zone), None), region=list(REGION), base_commit=unknown))
    assert r.status_code == 422 and r.json()["field"] == "base_commit", r.text
    assert r.json()["detail"] == f"the farm has never seen commit {unknown}: push it first, or preview the whole " \
                                 "zone (no --region)"
    # a commit without a checked-in bake (the artist's first commit, before the farm's check-in)
    first = git(rf.remote, "rev-list", "--max-parents=0", "main")
    r = rf.client.post("/bakes", json=bake_request(
        "plaza", "noon", "ao", zone_files(load_zone(rf.zone), None), region=list(REGION), base_commit=first))
    assert r.status_code == 422 and r.json()["field"] == "base_commit", r.text
    assert "has no checked-in baked/plaza/ao.exr" in r.text and "preview the whole zone" in r.text
    # the zone's layout changed since the base commit's bake: its texture cannot take the region
    import shutil

    other = tmp_path / "zones" / "plaza"
    shutil.copytree(rf.zone, other)
    (other / "zone.toml").write_text(ZONE_TOML.replace("resolution = 32", "resolution = 16"))
    files = zone_files(load_zone(other), None)
    upload_inputs(rf.client, files)
    r = rf.client.post("/bakes", json=bake_request("plaza", "noon", "ao", files, region=list(REGION),
                                                   base_commit=rf.base))
    assert r.status_code == 422 and r.json()["field"] == "base_commit", r.text
    assert "baked/plaza/ao.exr at" in r.text and "resolution 32" in r.text and "preview the whole zone" in r.text
