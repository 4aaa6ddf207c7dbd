"""The farm's assembly, streamed and in parallel, writes the bytes the old one-bake-at-a-time
assembly writes (issue 14).

A real queue (SQLite) and store in the test process, the :class:`Assembler` with its streamer,
and the stored tiles of tests/fixtures/assembly (a 64-texel zone, 16-texel tiles, baked once by
the C++ worker) uploaded as a worker would, in plan order and in reverse (the last tile then lands
in level 0, the largest).  The textures and slices must be the ones pinned before the change
(tests/test_assembly_pinned.py), and every file -- previews and manifest too -- the same with 1
and 4 assembler threads, streamed or not.
"""

from __future__ import annotations

import hashlib
import sys
import time
from pathlib import Path

import pytest

from bakefarm.farm.assemble import Assembler
from bakefarm.farm.submit import BakeSpec, submit
from bakefarm.queue.db import make_engine, migrate
from bakefarm.queue.machine import Farm, FarmConfig
from bakefarm.store import LocalStore

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_assembly_pinned import FIXTURE, PINNED_SHA256  # noqa: E402

PRODUCTS = ("irradiance", "ao", "height")


def _digests(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def assemble_on_a_farm(root: Path, *, threads: int, stream: bool, reverse: bool = False) -> tuple[dict, Assembler]:
    """The three products of the fixture zone baked "by a worker" (the stored tiles uploaded) and
    assembled by an Assembler; ``{product: {path: sha256}}`` of each bake's results folder."""
    engine = make_engine(root / "q.db")
    migrate(engine)
    farm = Farm(engine, FarmConfig(lease_seconds=600, max_attempts=3, blocklist_after=2))
    store = LocalStore(root / "store")
    zone_dir = FIXTURE / "street"
    files = [{"path": p.relative_to(zone_dir).as_posix(), "sha256": store.put_file(p)}
             for p in sorted(zone_dir.rglob("*")) if p.is_file()]
    bakes = {product: submit(farm, store, root / "zones", BakeSpec(zone="street", product=product, files=files,
                                                                    tod="noon", source="commit")).bake_id
             for product in PRODUCTS}
    asm = Assembler(farm, store, root / "zones", root / "results", threads=threads, stream=stream)
    asm.start()
    try:
        worker, _ = farm.register_worker("w", "host", "test", 1)
        leases = []
        while (grant := farm.lease(worker)) is not None:
            leases.append(grant)
        assert len(leases) == 58
        for grant in reversed(leases) if reverse else leases:
            tile = FIXTURE / "tiles" / f"{grant.job['job_id']}.exr"
            _, finished = farm.complete(worker, grant.lease_id, store.put_file(tile), tile.stat().st_size)
            if finished:
                asm.kick()
            elif asm.streamer is not None:
                asm.streamer.drain()  # the next tile lands after this one is handled, as on a farm
        deadline = time.monotonic() + 60
        while any(farm.bake_row(b)["state"] != "done" for b in bakes.values()):
            states = {p: farm.bake_row(b)["state"] for p, b in bakes.items()}
            assert "failed" not in states.values(), {p: farm.bake_row(b)["message"] for p, b in bakes.items()}
            assert time.monotonic() < deadline, states
            time.sleep(0.05)
    finally:
        asm.stop()
        engine.dispose()
    return {product: _digests(root / "results" / b) for product, b in bakes.items()}, asm


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One bake at a time, nothing streamed: the assembly as it was."""
    got, _ = assemble_on_a_farm(tmp_path_factory.mktemp("reference"), threads=1, stream=False)
    return got


def test_the_old_path_on_the_farm_gives_the_pinned_textures_and_slices(reference):
    for product in PRODUCTS:
        assert {k: reference[product].get(k) for k in PINNED_SHA256[product]} == PINNED_SHA256[product]


@pytest.mark.parametrize(("threads", "reverse"), [(4, False), (2, True), (1, True)])
def test_streamed_parallel_assembly_writes_the_same_bytes(tmp_path, reference, threads, reverse):
    got, asm = assemble_on_a_farm(tmp_path, threads=threads, stream=True, reverse=reverse)
    assert got == reference
    # the levels were prepared while the tiles landed (all but the last tile's level, at least)
    assert asm.streamer is not None and asm.streamer.prepared_levels >= len(PRODUCTS)
