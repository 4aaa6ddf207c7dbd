"""bakefarm.queue and artists: named tokens (stored hashed), who submitted a bake, per-artist fair
share ahead of commit bakes, supersede of an artist's own stale bake, cancel of their own bakes
only -- on a real SQLite file and a real PostgreSQL, with a controlled clock."""

from __future__ import annotations

import json

import pytest
from farmkit import postgres  # noqa: F401  (the PostgreSQL cluster fixture)
from sqlalchemy import select
from test_queue import Clock, engine, jobs, make_farm  # noqa: F401  (engine: the SQLite/PostgreSQL fixture)

from bakefarm.queue.base import token_hash
from bakefarm.queue.machine import Conflict, Forbidden, Invalid, NotFound
from bakefarm.queue.models import ArtistToken


@pytest.fixture
def farm(engine):  # noqa: F811
    return make_farm(engine, Clock())


def bake(farm, n=3, source="artist", prefix="j", *, by=None, zone="z", files=(("a.glb", "1"),), **kw):
    return farm.create_bake(zone=zone, tod=None, product="ao", quality=kw.pop("quality", "preview"), source=source,
                            jobs=jobs(n, prefix), key=kw.pop("key", prefix + source), assemble=False,
                            submitted_by=by, inputs=[{"path": p, "sha256": h * 64} for p, h in files], **kw)


def lease_order(farm, worker, names: dict[str, str], n: int) -> str:
    """The next ``n`` leases (each completed at once), as the letters ``names`` gives their bakes."""
    out = []
    for _ in range(n):
        g = farm.lease(worker)
        out.append(names[g.bake_id])
        farm.complete(worker, g.lease_id, "0" * 64, 1)
    return "".join(out)


# --------------------------------------------------------------------------- tokens
def test_artist_tokens_are_stored_hashed_listed_and_revoked(farm):
    token = farm.add_artist("alice")
    assert len(token) >= 43  # 32 random bytes, URL-safe base64
    with farm.engine.connect() as conn:
        row = conn.execute(select(ArtistToken.__table__)).one()
    assert row.name == "alice" and row.token_hash == token_hash(token) and token not in row.token_hash
    assert farm.artist_for_token(token) == ("alice", False)
    assert farm.artist_for_token(token + "x") is None and farm.artist_for_token("") is None
    bob = farm.add_artist("bob.k_2-x")
    assert bob != token
    assert [(a["name"], a["revoked_at"]) for a in farm.list_artists()] == [("alice", None), ("bob.k_2-x", None)]
    assert "token_hash" not in farm.list_artists()[0]

    with pytest.raises(Conflict, match="artist alice already exists: choose another name"):
        farm.add_artist("alice")
    for bad in ("Alice", "-x", "", "a" * 65, "a/b", "a b"):
        with pytest.raises(Invalid, match="is not an artist name"):
            farm.add_artist(bad)
    with pytest.raises(NotFound, match="no artist carol"):
        farm.revoke_artist("carol")

    farm.clock_.t += 5
    assert farm.revoke_artist("alice")["revoked_at"] == farm.clock_.t
    assert farm.artist_for_token(token) == ("alice", True)  # the service answers 401
    assert farm.artist_for_token(bob) == ("bob.k_2-x", False)
    with pytest.raises(Conflict, match="already revoked"):
        farm.revoke_artist("alice")
    with pytest.raises(Conflict, match=r"already exists \(revoked; names are never reused"):
        farm.add_artist("alice")
    assert farm.add_artist("a" * 64)


def test_a_bake_records_who_submitted_it_and_its_region(farm):
    a = bake(farm, by="alice", region=(1.0, 2.0, 3.5, 4.0), base_commit="c" * 40)
    c = bake(farm, source="commit", prefix="c")
    row = farm.bake(a)
    assert (row["submitted_by"], json.loads(row["region"]), row["base_commit"]) == ("alice", [1, 2, 3.5, 4],
                                                                                    "c" * 40)
    row = farm.bake(c)
    assert (row["submitted_by"], row["region"], row["base_commit"]) == (None, None, None)


# --------------------------------------------------------------------------- ordering
def test_the_artist_is_the_fair_share_entity_not_the_bake(farm):
    """Artist A queued three bakes, B one: B's bake is not crowded out (it leases every other
    time until it is done, not once in four), A's own bakes go oldest first, and the commit
    bake gets its one lease in every ten of an artist."""
    w, _ = farm.register_worker("w", "h", "1", 1)
    c = bake(farm, 40, "commit", "c")
    a1, a2, a3 = (bake(farm, 4, prefix=p, by="alice") for p in ("a1", "a2", "a3"))
    b1 = bake(farm, 4, prefix="b1", by="bob")
    names = {c: "c", a1: "1", a2: "2", a3: "3", b1: "B"}
    order = lease_order(farm, w, names, 20)
    # B1's four leases alternate with A's; A's bakes one after another; the commit bake once in
    # each 10 leases of an artist (at virtual time 1.0 the artist wins the tie on priority)
    assert order == "1Bc1B1B1B" + "2222" + "333" + "c" + "3" + "cc"
    assert [farm.bake(b)["state"] for b in (a1, a2, a3, b1)] == ["done"] * 4
    assert farm.bake(c)["state"] == "running"


def test_two_artists_interleave_ahead_of_a_running_commit_bake(farm):
    """The acceptance order: a commit bake is running when two artists submit; from then on the
    artists' leases alternate, the commit bake gets one lease, and both artists' bakes are done
    while the commit bake still has queued jobs."""
    w, _ = farm.register_worker("w", "h", "1", 1)
    c = bake(farm, 30, "commit", "c")
    assert lease_order(farm, w, {c: "c"}, 2) == "cc"
    a = bake(farm, 3, prefix="a", by="alice")
    b = bake(farm, 3, prefix="b", by="bob")
    order = lease_order(farm, w, {a: "A", b: "B", c: "c"}, 7)
    assert order == "ABcABAB"
    assert farm.bake(a)["state"] == farm.bake(b)["state"] == "done"
    assert farm.bake(c)["state"] == "running" and farm.bake(c)["progress"]["queued"] == 27


def test_a_new_bake_of_a_busy_artist_joins_the_artist_s_virtual_time(farm):
    """An artist cannot win leases by submitting another bake: it starts where their others are."""
    w, _ = farm.register_worker("w", "h", "1", 1)
    a1 = bake(farm, 10, prefix="a1", by="alice")
    b1 = bake(farm, 10, prefix="b1", by="bob")
    assert lease_order(farm, w, {a1: "A", b1: "B"}, 4) == "ABAB"
    a2 = bake(farm, 10, prefix="a2", by="alice")
    c = bake(farm, 10, prefix="c")  # the shared submit token's artist bake: its own entity
    # a2 waits behind a1 (same artist, older first); the shared token's bake c is one more entity
    assert lease_order(farm, w, {a1: "A", a2: "a", b1: "B", c: "s"}, 6) == "ABsABs"
    with farm.engine.connect() as conn:
        from bakefarm.queue.sql import B
        vp = dict(conn.execute(select(B.c.id, B.c.vpass)).all())
    assert vp[a1] == vp[a2]


# --------------------------------------------------------------------------- supersede
def test_an_artist_s_new_inputs_supersede_their_own_stale_bake_only(farm):
    w, _ = farm.register_worker("w", "h", "1", 1)
    old = bake(farm, 3, prefix="o", by="alice", files=(("a.glb", "1"),))
    final = bake(farm, 3, prefix="f", by="alice", files=(("a.glb", "1"),), quality="final")
    bobs = bake(farm, 3, prefix="b", by="bob", files=(("a.glb", "1"),))
    other_zone = bake(farm, 3, prefix="z", by="alice", zone="y", files=(("a.glb", "1"),))
    g = farm.lease(w)
    assert g.bake_id == old
    new = bake(farm, 3, prefix="n", by="alice", files=(("a.glb", "2"),))
    row = farm.bake(old)
    assert row["state"] == "cancelled" and f"superseded by alice's newer bake {new[:8]}" in row["message"]
    assert row["progress"]["cancelled"] == 2 and row["progress"]["leased"] == 1  # the leased job finishes
    assert farm.bake(final)["state"] == "cancelled"  # the final quality of the old inputs is stale too
    assert farm.bake(bobs)["state"] == "queued" and farm.bake(other_zone)["state"] == "queued"
    assert farm.complete(w, g.lease_id, "0" * 64, 1) == ("created", None)  # kept as cache

    # the final quality of the same inputs runs beside the preview; a region is other inputs
    new_final = bake(farm, 3, prefix="nf", by="alice", files=(("a.glb", "2"),), quality="final")
    assert farm.bake(new)["state"] == "queued" and farm.bake(new_final)["state"] == "queued"
    region = bake(farm, 3, prefix="r", by="alice", files=(("a.glb", "2"),), region=(0, 0, 1, 1),
                  base_commit="a" * 40)
    assert farm.bake(new)["state"] == farm.bake(new_final)["state"] == "cancelled"
    moved = bake(farm, 3, prefix="r2", by="alice", files=(("a.glb", "2"),), region=(0, 0, 2, 1),
                 base_commit="a" * 40)
    assert farm.bake(region)["state"] == "cancelled" and farm.bake(moved)["state"] == "queued"
    assert farm.bake(bobs)["state"] == "queued"  # never another artist's
    cancelled = [d["bake_id"] for k, d in farm.events if k == "bake_cancelled"]
    assert bobs not in cancelled and other_zone not in cancelled


def test_the_same_files_in_another_order_are_not_stale(farm):
    first = bake(farm, 2, prefix="p", by="alice", files=(("a.glb", "1"), ("b.bin", "2")))
    bake(farm, 2, prefix="q", by="alice", files=(("b.bin", "2"), ("a.glb", "1")), samples=64)
    assert farm.bake(first)["state"] == "queued"


# --------------------------------------------------------------------------- cancel
def test_an_artist_cancels_only_their_own_bakes(farm):
    mine = bake(farm, 2, prefix="m", by="alice")
    bobs = bake(farm, 2, prefix="b", by="bob")
    commit = bake(farm, 2, "commit", "c", source_ref="f" * 40)
    shared = bake(farm, 2, prefix="s")
    with pytest.raises(Forbidden, match="submitted by artist bob: artist alice's token may cancel only"):
        farm.cancel_bake(bobs, artist="alice")
    with pytest.raises(Forbidden, match=r"submitted by a commit \(ffffffffffff\)"):
        farm.cancel_bake(commit, artist="alice")
    with pytest.raises(Forbidden, match="submitted by the shared submit token"):
        farm.cancel_bake(shared, artist="alice")
    with pytest.raises(NotFound):
        farm.cancel_bake("0" * 32, artist="alice")
    assert farm.bake(bobs)["state"] == "queued"
    assert farm.cancel_bake(mine, artist="alice")["state"] == "cancelled"
    with pytest.raises(Conflict):
        farm.cancel_bake(mine, artist="alice")
    # without an artist (the shared submit token) any bake
    assert farm.cancel_bake(bobs)["state"] == "cancelled"


def test_a_commit_s_bakes_run_one_after_another_and_other_commits_and_artists_interleave(farm):
    """The bakes of one commit (the same source_ref) run in order, so the first is assembled
    while the next bakes; another commit and an artist still get their fair share at once."""
    w, _ = farm.register_worker("w", "h", "1", 1)
    c1 = bake(farm, 3, "commit", "c1", source_ref="abc")
    c2 = bake(farm, 3, "commit", "c2", source_ref="abc")
    c3 = bake(farm, 2, "commit", "c3", source_ref="abc")
    assert lease_order(farm, w, {c1: "1", c2: "2", c3: "3"}, 4) == "1112"
    assert farm.bake(c1)["state"] == "done" and farm.bake(c3)["state"] == "queued"
    d = bake(farm, 3, "commit", "d", source_ref="def")  # another commit: its own entity
    a = bake(farm, 2, prefix="a", by="alice")
    order = lease_order(farm, w, {c2: "2", c3: "3", d: "d", a: "A"}, 9)
    assert order == "A2dA2d3d3"  # stride: the artist (priority 10) at 4.0, 4.1; c2 and d at 4, 5
    assert all(farm.bake(b)["state"] == "done" for b in (c2, c3, d, a))
