"""bakefarm.farm.submit, the one submit of the API and the watcher, on a real blob store and a
real SQLite file and PostgreSQL: the key is the watcher's inputs hash, identical inputs dedupe,
and earlier results are taken over only by jobs whose documents are equal."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from bakefarm.farm.inputs import inputs_key
from bakefarm.farm.submit import BakeSpec, enqueue, prepare, submit
from bakefarm.farm_cli import zone_files
from bakefarm.queue.db import make_engine, migrate
from bakefarm.queue.machine import Farm
from bakefarm.states import BakeState, JobState
from bakefarm.store import LocalStore
from bakefarm.vcs.changes import inputs_hash, product_inputs
from bakefarm.zones import load_lighting, load_zone

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "farm"))
from farmkit import make_zone, postgres  # noqa: E402,F401  (the PostgreSQL cluster fixture)


@pytest.fixture(params=["sqlite", "postgresql"])
def farm(request, tmp_path):
    url = tmp_path / "q.db" if request.param == "sqlite" else request.getfixturevalue("postgres").new_database()
    engine = make_engine(url)
    migrate(engine)
    yield Farm(engine)
    engine.dispose()


def stored(store: LocalStore, zone_dir: Path, tod: str | None) -> list[dict]:
    """The zone's input files put into the store, as a submit lists them."""
    zone = load_zone(zone_dir)
    files = zone_files(zone, load_lighting(zone, tod) if tod else None)
    for f in files:
        store.put_file(f["file"])
    return [{"path": f["path"], "sha256": f["sha256"]} for f in files]


def spec(store, zone_dir, product="ao", tod=None, **kw) -> BakeSpec:
    return BakeSpec(zone=zone_dir.name, product=product, tod=tod, files=stored(store, zone_dir, tod), **kw)


def test_the_farm_key_is_the_watchers_inputs_hash(tmp_path):
    """One function keys both: the farm's key of a submitted zone equals the hash the watcher
    computes of the same zone folder (before issue 10 the farm hashed the files' bytes)."""
    store = LocalStore(tmp_path / "blobs")
    zone_dir = make_zone(tmp_path / "assets")
    zone = load_zone(zone_dir)
    for product, tod in (("irradiance", "noon"), ("ao", None), ("height", None)):
        lighting = load_lighting(zone, tod) if tod else None
        from bakefarm import __version__

        watcher = inputs_hash(product_inputs(zone, lighting, product, quality="final", samples=4, baker=__version__))
        prepared = prepare(store, tmp_path / "zones", spec(store, zone_dir, product, tod, quality="final", samples=4))
        assert prepared.key == watcher == inputs_key(zone, lighting, product, quality="final", samples=4)
    # a comment or a different tiling changes no bit: the same key
    toml = zone_dir / "zone.toml"
    toml.write_text("# a comment\n" + toml.read_text().replace("tile_size = 8", "tile_size = 16"))
    again = prepare(store, tmp_path / "zones", spec(store, zone_dir, "height", None, quality="final", samples=4))
    assert again.key == prepared.key and len(again.jobs) != len(prepared.jobs)


def test_the_key_follows_the_samples_each_product_takes_at_final(tmp_path, monkeypatch):
    """At final ao and height take their own samples (bakefarm.estimators.FINAL_PRODUCT_SAMPLES):
    a change of those changes their keys, so a farm never reuses a texture baked at the old count."""
    from bakefarm import estimators

    zone = load_zone(make_zone(tmp_path / "assets"))
    before = {p: inputs_key(zone, None, p, quality="final", samples=None) for p in ("ao", "height")}
    monkeypatch.setitem(estimators.FINAL_PRODUCT_SAMPLES, "height", 1)
    assert inputs_key(zone, None, "height", quality="final", samples=None) != before["height"]
    assert inputs_key(zone, None, "ao", quality="final", samples=None) == before["ao"]


def test_identical_inputs_dedupe_and_force_bakes_again(tmp_path, farm):
    store = LocalStore(tmp_path / "blobs")
    zone_dir = make_zone(tmp_path / "assets")
    first = submit(farm, store, tmp_path / "zones", spec(store, zone_dir, source="commit", source_ref="c1"))
    assert not first.deduplicated and first.jobs == 5
    again = submit(farm, store, tmp_path / "zones", spec(store, zone_dir, source="artist"))
    assert again.deduplicated and again.bake_id == first.bake_id and again.key == first.key
    forced = submit(farm, store, tmp_path / "zones", spec(store, zone_dir, force=True))
    assert not forced.deduplicated and forced.bake_id != first.bake_id and forced.reused == 0
    assert farm.bake_row(first.bake_id)["state"] is BakeState.QUEUED


def test_a_resubmit_takes_over_done_results_only_of_equal_job_documents(tmp_path, farm):
    """A bake whose jobs were done and which then failed: a resubmit of the same job documents
    takes over their results; a resubmit with another tiling (same key, other jobs) takes none."""
    store = LocalStore(tmp_path / "blobs")
    zone_dir = make_zone(tmp_path / "assets")
    zones = tmp_path / "zones"
    first = submit(farm, store, zones, spec(store, zone_dir))
    wid, _ = farm.register_worker("w", "h", "1", 1)
    tile = tmp_path / "tile.bin"
    for n in range(first.jobs):
        grant = farm.lease(wid)
        tile.write_bytes(b"tile %d" % n)
        sha = store.put_file(tile)
        if n < first.jobs - 1:
            farm.complete(wid, grant.lease_id, sha, tile.stat().st_size)
        else:  # the last job fails for good: the bake fails, four done results stay
            farm.fail(wid, grant.lease_id, "broken", bad_input=True)
    assert farm.bake_row(first.bake_id)["state"] is BakeState.FAILED
    resubmit = submit(farm, store, zones, spec(store, zone_dir))
    assert not resubmit.deduplicated and resubmit.reused == 4
    states = sorted(j["state"] for j in farm.jobs(resubmit.bake_id))
    assert states == [JobState.DONE] * 4 + [JobState.QUEUED]
    farm.cancel_bake(resubmit.bake_id)
    toml = zone_dir / "zone.toml"
    toml.write_text(toml.read_text().replace("tile_size = 8", "tile_size = 16"))
    retiled = enqueue(farm, store, prepare(store, zones, spec(store, zone_dir)))
    assert retiled.key == first.key and retiled.reused == 0 and retiled.jobs != first.jobs
