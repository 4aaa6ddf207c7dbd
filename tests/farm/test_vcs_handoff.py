"""The files a check-in takes from a farm bake (bakefarm.vcs.backend.FarmBackend.result_files):
the bytes the scheduler's assembly just handed off in memory (bakefarm.farm.handoff), else the
blob store's, always exactly the files and bytes of the bake's result folder that
:func:`bakefarm.vcs.backend.package_result` takes, and a blob corrupt in the store is refused.

A real queue (SQLite), store and :class:`Assembler`; the stored worker tiles of
tests/fixtures/assembly uploaded as a worker would (tests/farm/test_stream_assembly.py).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest

from bakefarm.farm.assemble import Assembler
from bakefarm.farm.handoff import HANDOFF, Handoff
from bakefarm.farm.submit import BakeSpec, submit
from bakefarm.queue.db import make_engine, migrate
from bakefarm.queue.machine import Farm, FarmConfig
from bakefarm.store import LocalStore
from bakefarm.vcs.backend import FarmBackend, ResultError, package_result
from bakefarm.vcs.changes import ProductKey

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_assembly_pinned import FIXTURE  # noqa: E402


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """The fixture zone's irradiance and ao bakes, assembled: (farm, store, {product: bake id}, root)."""
    root = tmp_path_factory.mktemp("handoff")
    engine = make_engine(root / "q.db")
    migrate(engine)
    farm = Farm(engine, FarmConfig(lease_seconds=600, max_attempts=3, blocklist_after=2))
    store = LocalStore(root / "store")
    zone_dir = FIXTURE / "street"
    files = [{"path": p.relative_to(zone_dir).as_posix(), "sha256": store.put_file(p)}
             for p in sorted(zone_dir.rglob("*")) if p.is_file()]
    bakes = {product: submit(farm, store, root / "zones", BakeSpec(zone="street", product=product, files=files,
                                                                    tod="noon", source="commit")).bake_id
             for product in ("irradiance", "ao")}
    asm = Assembler(farm, store, root / "zones", root / "results", threads=2)
    asm.start()
    try:
        worker, _ = farm.register_worker("w", "host", "test", 1)
        while (grant := farm.lease(worker)) is not None:
            tile = FIXTURE / "tiles" / f"{grant.job['job_id']}.exr"
            _, finished = farm.complete(worker, grant.lease_id, store.put_file(tile), tile.stat().st_size)
            if finished:
                asm.kick()
        deadline = time.monotonic() + 60
        while any(farm.bake_row(b)["state"] != "done" for b in bakes.values()):
            assert time.monotonic() < deadline, {p: farm.bake_row(b)["state"] for p, b in bakes.items()}
            time.sleep(0.05)
    finally:
        asm.stop()
    yield farm, store, bakes, root
    engine.dispose()


def key_of(product: str) -> ProductKey:
    return ProductKey("street", "noon" if product == "irradiance" else None, product)


@pytest.mark.parametrize("product", ["irradiance", "ao"])
def test_the_check_in_gets_the_result_folders_files_from_memory_then_from_the_store(baked, product, monkeypatch):
    farm, store, bakes, root = baked
    backend = FarmBackend(farm, store, root / "zones")
    want = package_result(key_of(product), root / "results" / bakes[product])
    assert sorted(want) == sorted([f"{product}.exr", f"{product}_contact.png", f"{product}_section.png"])
    hits = HANDOFF.hits
    assert backend.result_files(bakes[product], key_of(product)) == want
    assert HANDOFF.hits == hits + 3  # all three handed off by the assembly in this process
    monkeypatch.setattr("bakefarm.farm.handoff.HANDOFF", Handoff())  # another process: nothing held
    assert backend.result_files(bakes[product], key_of(product)) == want


def test_a_blob_corrupt_in_the_store_is_refused_naming_the_file(baked, monkeypatch):
    farm, store, bakes, root = baked
    monkeypatch.setattr("bakefarm.farm.handoff.HANDOFF", Handoff())
    result = json.loads(farm.bake_row(bakes["ao"])["result"])
    (sha,) = [o["sha256"] for o in result["outputs"] if o["path"] == "previews/ao_contact.png"]
    blob = next(p for p in (root / "store").rglob(sha) if p.is_file())
    good = blob.read_bytes()
    try:
        blob.chmod(0o644)
        blob.write_bytes(good[:-1] + bytes([good[-1] ^ 1]))
        with pytest.raises(ResultError, match="previews/ao_contact.png.*corrupt"):
            FarmBackend(farm, store, root / "zones").result_files(bakes["ao"], key_of("ao"))
    finally:
        blob.write_bytes(good)


def test_the_handoff_keeps_the_newest_blobs_within_its_limit():
    h = Handoff(limit_bytes=10)
    h.keep("a", b"12345")
    h.keep("b", b"12345")
    h.keep("c", b"123")  # over 10 bytes: the oldest goes
    assert (h.get("a"), h.get("b"), h.get("c")) == (None, b"12345", b"123")
    h.keep("big", b"x" * 11)  # never held: larger than the whole limit
    assert h.get("big") is None and h.get("b") == b"12345"
