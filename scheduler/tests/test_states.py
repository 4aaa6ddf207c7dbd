"""The one state vocabulary (bakefarm.states): the transition tables, the check used where a
state changes, the database column that refuses a value that is no state, and the watcher's
state.json (an old file still loads, its products as enum stages)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from sqlalchemy import insert, select

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bakefarm.states import (
    ACTIVE_BAKE_STATES,
    BAKE_TRANSITIONS,
    FINAL_BAKE_STATES,
    JOB_TRANSITIONS,
    PRODUCT_TRANSITIONS,
    WORKER_TRANSITIONS,
    BakeState,
    IllegalTransition,
    JobState,
    ProductStage,
    WorkerState,
)


def test_every_state_is_reachable_and_the_final_states_are_the_ends():
    for table in (JOB_TRANSITIONS, BAKE_TRANSITIONS, WORKER_TRANSITIONS, PRODUCT_TRANSITIONS):
        reached = set(table.initial) | {b for _, b in table.moves}
        assert reached == set(table.states), table.name
    assert FINAL_BAKE_STATES == (BakeState.DONE, BakeState.FAILED, BakeState.CANCELLED)
    assert set(JOB_TRANSITIONS.final()) == {JobState.FAILED, JobState.CANCELLED}  # done can be reopened
    assert ACTIVE_BAKE_STATES == (BakeState.QUEUED, BakeState.RUNNING)
    assert WORKER_TRANSITIONS.final() == (WorkerState.SIGNED_OFF,)
    assert set(PRODUCT_TRANSITIONS.final()) == {ProductStage.CHECKED_IN, ProductStage.SUPERSEDED,
                                                ProductStage.FAILED}


def test_check_returns_the_enum_and_refuses_what_is_not_in_the_table():
    assert JOB_TRANSITIONS.check("queued", "leased") is JobState.LEASED
    assert BAKE_TRANSITIONS.check(None, "queued") is BakeState.QUEUED
    with pytest.raises(IllegalTransition, match="bake done -> running: not in the bake transition table"):
        BAKE_TRANSITIONS.check(BakeState.DONE, BakeState.RUNNING)
    with pytest.raises(IllegalTransition, match="a new job cannot start leased"):
        JOB_TRANSITIONS.check(None, JobState.LEASED)
    with pytest.raises(IllegalTransition, match="not a JobState"):
        JOB_TRANSITIONS.check("queued", "finished")
    with pytest.raises(IllegalTransition):
        PRODUCT_TRANSITIONS.check(ProductStage.CHECKED_IN, ProductStage.BAKING)
    assert JOB_TRANSITIONS.sources(JobState.CANCELLED) == (JobState.QUEUED, JobState.LEASED)


def test_states_are_their_strings_in_json_and_the_database(tmp_path):
    from bakefarm.queue.db import make_engine, migrate
    from bakefarm.queue.machine import Farm
    from bakefarm.queue.models import Bake

    assert json.dumps({"state": BakeState.ASSEMBLING}) == '{"state": "assembling"}'
    engine = make_engine(f"sqlite:///{tmp_path / 'q.db'}")
    migrate(engine)
    farm = Farm(engine)
    doc = {"job_id": "j0", "product": "ao", "level": 0, "tile": {"width": 4, "height": 4}}
    bake_id = farm.create_bake(zone="z", tod=None, product="ao", quality="preview", source="artist",
                               jobs=[doc], key="k" * 64)
    row = farm.bake_row(bake_id)
    assert row["state"] is BakeState.QUEUED and row["state"] == "queued"
    with engine.connect() as conn:  # the column stores the plain value
        assert conn.exec_driver_sql("SELECT state FROM bakes").scalar() == "queued"
    # a value that is no bake state never reaches the table
    with pytest.raises(Exception, match="'bogus' is not a valid BakeState"):
        with engine.begin() as conn:
            conn.execute(insert(Bake.__table__).values(
                id="x" * 32, seq=99, key="k", zone="z", product="ao", quality="preview", source="artist",
                priority=1, state="bogus", created_at=0.0))
    with engine.connect() as conn:
        assert conn.execute(select(Bake.__table__.c.id)).scalars().all() == [bake_id]
    assert farm.list_bakes(states=["queued", "bogus"])[0]["id"] == bake_id  # a name that is no state matches nothing


def test_an_old_watcher_state_file_loads_with_its_products_as_stages(tmp_path):
    import vcskit
    from test_vcs import FakeBackend, mirror_watcher

    remote, _ = vcskit.make_remote(tmp_path, zones=("harbour",))
    w = mirror_watcher(tmp_path, remote, FakeBackend(auto=False))
    state = Path(w.config.state_path)  # the file an older version wrote (bare strings)
    state.parent.mkdir(parents=True, exist_ok=True)
    old = w._empty() | {"products": {
        "harbour/ao": {"inputs_hash": "a" * 64, "source_commit": "c" * 40, "state": "baking", "handle": "h1",
                       "message": "", "cached": False, "submitted_at": 1.0, "inputs": {}, "zone_tree": None},
        "harbour/height": {"inputs_hash": "b" * 64, "source_commit": "c" * 40, "state": "ready", "handle": "h2",
                           "message": "", "cached": True, "submitted_at": 1.0, "inputs": {}, "zone_tree": None},
        "harbour/noon/irradiance": {"inputs_hash": "d" * 64, "source_commit": "c" * 40, "state": "exploded",
                                    "handle": "h3"},
    }}
    state.write_text(json.dumps(old))
    w2 = mirror_watcher(tmp_path, remote, FakeBackend(auto=False))
    products = w2.state["products"]
    assert {k: e["state"] for k, e in products.items()} == {"harbour/ao": ProductStage.BAKING,
                                                            "harbour/height": ProductStage.READY}
    assert all(isinstance(e["state"], ProductStage) for e in products.values())
    assert products["harbour/ao"]["handle"] == "h1"
    w2._save()  # and it is written back as plain strings
    again = json.loads(state.read_text())
    assert {k: e["state"] for k, e in again["products"].items()} == {"harbour/ao": "baking", "harbour/height": "ready"}
