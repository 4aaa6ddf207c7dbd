"""Named artist tokens on a real farm (the app under uvicorn, SQLite and PostgreSQL, tokens made
with the real `bakefarm artist` command against the farm's database): what an artist token may
do and the 403/401 it gets otherwise, who submitted each bake (API, `bakefarm status`), an
artist's re-submit superseding their own stale bake, and -- with two real C++ workers -- two
artists' bakes interleaving ahead of a running commit bake."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import httpx
from farmkit import (
    BAKEFARM,
    SUBMIT_TOKEN,
    WORKER_TOKEN,
    ThreadServer,
    make_settings,
    make_zone,
    stop_process,
    submitter,
    wait_bake,
    wait_until,
)

from bakefarm.farm_cli import submit
from bakefarm_service.deps import ARTIST_SCOPE

PROBLEM = "application/problem+json"


def bakefarm(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("BAKEFARM_")}
    return subprocess.run([BAKEFARM, *args], capture_output=True, text=True, timeout=120, env={**clean, **(env or {})})


def add_artist(farm: ThreadServer, name: str) -> str:
    """``bakefarm artist add NAME`` on the scheduler's database (as the admin runs it): the token."""
    s = farm.settings
    r = bakefarm("artist", "add", name, "--data", str(s.data_dir), "--db", s.database_url)
    assert r.returncode == 0, r.stderr
    token = r.stdout.strip()
    assert len(token.splitlines()) == 1 and f"artist {name} added" in r.stderr
    return token


def client(url: str, token: str) -> httpx.Client:
    return httpx.Client(base_url=url + "/api/v1", headers={"Authorization": f"Bearer {token}"}, timeout=60)


def refused(r: httpx.Response, status: int, *words: str) -> dict:
    assert r.status_code == status, (r.status_code, r.text)
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    for w in words:
        assert w in body["detail"], body
    return body


def body_of(zone_dir: Path, **kw) -> dict:
    """A POST /bakes body for the zone's height product (files uploaded by an earlier submit)."""
    from bakefarm.farm_cli import zone_files
    from bakefarm.zones import load_zone

    files = [{"path": f["path"], "sha256": f["sha256"]} for f in zone_files(load_zone(zone_dir), None)]
    return {"zone": zone_dir.name, "product": "height", "files": files, **kw}


def test_artist_token_scopes_submitted_by_and_revoke(start_farm, tmp_path):
    farm = start_farm()
    alice, bob = add_artist(farm, "alice"), farm.state.farm.add_artist("bob")
    r = bakefarm("artist", "add", "alice", "--db", farm.settings.database_url, "--data", str(farm.settings.data_dir))
    assert r.returncode == 1 and r.stderr.strip() == ("bakefarm: error: artist add: artist alice already exists: "
                                                      "choose another name")
    zone = make_zone(tmp_path / "zones")
    api = farm.url + "/api/v1"

    # submit: blobs (missing + put) and POST /bakes with the artist token; who is recorded
    with client(farm.url, alice) as c:
        (mine,) = submit(c, zone, None, ("height",))
    assert mine["submitted_by"] == "alice" and mine["source"] == "artist" and mine["priority"] == 10
    with submitter(farm.url) as s:
        (shared,) = submit(s, zone, None, ("ao",))
        assert shared["submitted_by"] is None
        listed = {b["bake_id"]: b for b in s.get("/bakes").json()}
    assert listed[mine["bake_id"]]["submitted_by"] == "alice"
    assert httpx.get(f"{api}/bakes/{mine['bake_id']}").json()["submitted_by"] == "alice"  # reads are open

    with client(farm.url, bob) as c:
        # the body cannot say who submitted, nor get around the fair share
        r = c.post("/bakes", json=body_of(zone, submitted_by="bob", force=True))
        assert r.status_code == 422 and r.json()["field"] == "submitted_by"
        assert refused(c.post("/bakes", json=body_of(zone, source="commit", force=True)), 403,
                       ARTIST_SCOPE)["field"] == "source"
        assert refused(c.post("/bakes", json=body_of(zone, priority=11, force=True)), 403, "at most 10",
                       "not 11")["field"] == "priority"
        low = c.post("/bakes", json=body_of(zone, priority=3, force=True))
        assert low.status_code == 201 and low.json()["submitted_by"] == "bob" and low.json()["priority"] == 3
        # uploads are allowed
        assert c.put(f"/blobs/{'b' * 64}", content=b"x").status_code == 422  # hashes to something else
        assert c.post("/blobs/missing", json={"sha256": ["a" * 64]}).json() == {"missing": ["a" * 64]}
        # cancel: only bob's own
        body = refused(c.post(f"/bakes/{mine['bake_id']}/cancel"), 403, "submitted by artist alice",
                       "artist bob's token may cancel only the bakes it submitted")
        assert body["field"] == "bake_id"
        refused(c.post(f"/bakes/{shared['bake_id']}/cancel"), 403, "submitted by the shared submit token")
        assert c.post(f"/bakes/{low.json()['bake_id']}/cancel").json()["state"] == "cancelled"
    assert httpx.get(f"{api}/bakes/{mine['bake_id']}").json()["state"] == "queued"
    # the region fields (schema checks)
    with client(farm.url, alice) as c:
        r = c.post("/bakes", json=body_of(zone, region=[0, 0, 4, 4]))
        assert r.status_code == 422 and r.json()["field"] == "base_commit" and "required when region" in r.text
        r = c.post("/bakes", json=body_of(zone, region=[4, 0, 0, 4], base_commit="a" * 40))
        assert r.status_code == 422 and r.json()["field"] == "region" and "x0 < x1" in r.text
        r = c.post("/bakes", json=body_of(zone, region=[0, 0, 4], base_commit="a" * 40))
        assert r.status_code == 422 and r.json()["field"] == "region"
        r = c.post("/bakes", json=body_of(zone, base_commit="A" * 40))
        assert r.status_code == 422 and r.json()["field"] == "base_commit"

    # a worker's calls: 403 saying what an artist token may do
    with client(farm.url, WORKER_TOKEN) as wc:
        session = wc.post("/workers/register", json={"name": "w", "hostname": "h", "version": "1",
                                                     "threads": 1}).json()
    wid = session["worker_id"]
    with client(farm.url, session["session_token"]) as wc:
        lease = wc.post(f"/workers/{wid}/lease").json()
    lid = lease["lease_id"]
    with client(farm.url, alice) as c:
        calls = [c.post("/workers/register", json={"name": "x", "hostname": "h", "version": "1", "threads": 1}),
                 c.post(f"/workers/{wid}/lease"),
                 c.post(f"/leases/{lid}/heartbeat", json={"done": 0, "total": 1}),
                 c.put(f"/leases/{lid}/result", content=b"exr", headers={"X-Content-SHA256": "0" * 64}),
                 c.post(f"/leases/{lid}/failure", json={"message": "no"}),
                 c.post(f"/workers/{wid}/sign-off")]
        for r in calls:
            refused(r, 403, ARTIST_SCOPE, "(this one is alice's)")
        # the shared submit token keeps its rights: it cancels an artist's bake
        assert c.get(f"/blobs/{'0' * 64}").status_code == 404  # reads need any valid token
    with submitter(farm.url) as s:
        assert s.post(f"/bakes/{mine['bake_id']}/cancel").json()["state"] == "cancelled"

    # revoke: 401 at once, from another process (the admin command)
    r = bakefarm("artist", "revoke", "alice", "--db", farm.settings.database_url)
    assert r.returncode == 0, r.stderr
    with client(farm.url, alice) as c:
        r = c.post("/blobs/missing", json={"sha256": ["a" * 64]})
        body = refused(r, 401, "the artist token of alice was revoked")
        assert r.headers["www-authenticate"] == "Bearer" and body["status"] == 401
        refused(c.get(f"/blobs/{'0' * 64}"), 401, "revoked")
    with client(farm.url, bob) as c:
        assert c.post("/blobs/missing", json={"sha256": []}).status_code == 200
    r = bakefarm("artist", "list", "--db", farm.settings.database_url)
    lines = r.stdout.splitlines()
    assert r.returncode == 0 and lines[0].split() == ["name", "created", "revoked"]
    assert [ln.split()[0] for ln in lines[1:]] == ["alice", "bob"] and lines[2].endswith(" -")
    assert not lines[1].endswith(" -")  # alice's revoke time


def test_an_artist_s_resubmit_supersedes_their_own_stale_bake(start_farm, tmp_path):
    farm = start_farm()
    alice, bob = farm.state.farm.add_artist("alice"), farm.state.farm.add_artist("bob")
    zone = make_zone(tmp_path / "zones")
    toml = zone / "zone.toml"
    original = toml.read_text()

    def edit(seed: int) -> None:  # another bake seed: other inputs of the same zone
        toml.write_text(original.replace("seed = 3", f"seed = {seed}"))

    edit(5)
    with client(farm.url, bob) as c:
        (bobs,) = submit(c, zone, None, ("height",))
    edit(3)
    with client(farm.url, alice) as c:
        (first,) = submit(c, zone, None, ("height",))
        (final,) = submit(c, zone, None, ("height",), quality="final")  # the same inputs: both kept
        assert c.get(f"/bakes/{first['bake_id']}").json()["state"] == "queued"
        edit(4)
        (second,) = submit(c, zone, None, ("height",))
        old = c.get(f"/bakes/{first['bake_id']}").json()
        assert old["state"] == "cancelled" and f"superseded by alice's newer bake {second['bake_id'][:8]}" \
            in old["message"]
        assert c.get(f"/bakes/{final['bake_id']}").json()["state"] == "cancelled"
        assert c.get(f"/bakes/{second['bake_id']}").json()["state"] == "queued"
        assert c.get(f"/bakes/{bobs['bake_id']}").json()["state"] == "queued"  # never another artist's
        (again,) = submit(c, zone, None, ("height",))  # the same inputs again: that bake
        assert again["bake_id"] == second["bake_id"] and again["deduplicated"]


def test_status_shows_who_and_cancel_takes_the_artist_token(tmp_path):
    farm = ThreadServer(make_settings(tmp_path, f"sqlite:///{tmp_path / 'farm.db'}"))
    try:
        alice, bob = add_artist(farm, "alice"), farm.state.farm.add_artist("bob")
        zone = make_zone(tmp_path / "zones")
        env = {"BAKEFARM_SERVER": farm.url, "BAKEFARM_SUBMIT_TOKEN": SUBMIT_TOKEN}
        r = bakefarm("submit", str(zone), "--products", "height", "--json",
                     env={**env, "BAKEFARM_ARTIST_TOKEN": alice})
        assert r.returncode == 0, r.stderr
        (bake,) = json.loads(r.stdout)
        assert bake["submitted_by"] == "alice"
        with submitter(farm.url) as s:  # the shared token
            submit(s, zone, None, ("ao",))
        r = bakefarm("status", "--once", env=env)
        assert r.returncode == 0, r.stderr
        lines = r.stdout.splitlines()
        head = [c.strip() for c in next(ln for ln in lines if "┃" in ln and "bake" in ln).split("┃")[1:-1]]
        rows = [[c.strip() for c in ln.split("│")[1:-1]] for ln in lines if ln.count("│") > 5]
        rows = [dict(zip(head, row, strict=True)) for row in rows if row[0] != "worker"]
        assert {row["product"]: row["by"] for row in rows if row["bake"]} == {"height": "alice", "ao": "-"}

        r = bakefarm("cancel", bake["bake_id"][:8], env={**env, "BAKEFARM_ARTIST_TOKEN": bob})
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 1 and len(lines) == 1 and "HTTP 403" in lines[0]
        assert "submitted by artist alice" in lines[0] and "refused the call" in lines[0]
        r = bakefarm("cancel", bake["bake_id"][:8], env={**env, "BAKEFARM_ARTIST_TOKEN": alice + "x"})
        assert r.returncode == 1 and "refused the token from BAKEFARM_ARTIST_TOKEN" in r.stderr
        assert "bakefarm artist add" in r.stderr
        r = bakefarm("cancel", bake["bake_id"][:8], env={**env, "BAKEFARM_ARTIST_TOKEN": alice})
        assert r.returncode == 0 and r.stdout.strip() == f"bake {bake['bake_id']}: cancelled", r.stderr
    finally:
        farm.stop()


# --------------------------------------------------------------------------- order, with real workers
def _start_worker(worker: Path, url: str, name: str, tmp_path: Path) -> subprocess.Popen:
    log = open(tmp_path / f"{name}.log", "ab")
    env = {**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN}
    return subprocess.Popen([str(worker), "run", "--server", url, "--name", name, "--cache",
                             str(tmp_path / f"cache-{name}"), "--threads", "1", "--wait", "2", "--backoff-max", "2"],
                            env=env, stdout=log, stderr=subprocess.STDOUT)


def _longest_run(letters: str) -> int:
    best = run = 0
    for i, ch in enumerate(letters):
        run = run + 1 if i and letters[i - 1] == ch else 1
        best = max(best, run)
    return best


def test_two_artists_interleave_ahead_of_a_running_commit_bake(start_farm, tmp_path, worker):
    """The issue's acceptance: a commit bake is running on two real workers when two artists
    submit; both artists' results arrive before the commit bake ends, and the job leases
    interleave the two artists (neither waits for the other's whole bake)."""
    farm = start_farm(heartbeat_interval_s=0.5)  # the cancel at the end reaches the workers soon
    core = farm.state.farm
    alice, bob = core.add_artist("alice"), core.add_artist("bob")  # what `bakefarm artist add` runs
    events: list[tuple[str, str]] = []
    observe = core.on_event

    def record(kind, fields):
        if kind in ("leased", "bake_created"):
            events.append((kind, fields["bake_id"]))
        observe(kind, fields)

    core.on_event = record
    # a commit bake of 80 jobs that take a while each (many samples): it is still running when the
    # artists' small bakes (5 quick jobs each) are baked and assembled
    commit_zone = make_zone(tmp_path / "c", "plaza", resolution=256, tile=32)
    with submitter(farm.url) as s:
        (commit,) = submit(s, commit_zone, None, ("ao",), source="commit", ref="f" * 40, samples=1024)
    workers = [_start_worker(worker, farm.url, f"w{i}", tmp_path) for i in range(2)]
    try:
        wait_until(lambda: httpx.get(f"{farm.url}/api/v1/bakes/{commit['bake_id']}").json()["progress"]["leased"] == 2,
                   60, "the commit bake running on both workers")
        # the artists press their buttons at the same moment: hold the workers while they submit
        for p in workers:
            p.send_signal(signal.SIGSTOP)
        zones = {name: make_zone(tmp_path / name, name) for name in ("alpha", "beta")}  # 5 ao jobs each
        with client(farm.url, alice) as a, client(farm.url, bob) as b:
            (mine,) = submit(a, zones["alpha"], None, ("ao",))
            (theirs,) = submit(b, zones["beta"], None, ("ao",))
        for p in workers:
            p.send_signal(signal.SIGCONT)
        done = [wait_bake(farm.url, x["bake_id"], timeout=120) for x in (mine, theirs)]
        assert [d["state"] for d in done] == ["done", "done"] and all(d["result_dir"] for d in done)
        c_now = httpx.get(f"{farm.url}/api/v1/bakes/{commit['bake_id']}").json()
        assert c_now["state"] == "running" and c_now["progress"]["queued"] > 0, c_now["progress"]
        with submitter(farm.url) as s:  # the test is over: the workers need not finish it
            assert s.post(f"/bakes/{commit['bake_id']}/cancel").json()["state"] == "cancelled"
    finally:
        for p in workers:
            stop_process(p)
    names = {mine["bake_id"]: "A", theirs["bake_id"]: "B", commit["bake_id"]: "c"}
    start = events.index(("bake_created", theirs["bake_id"]))
    order = "".join(names[b] for kind, b in events[start:] if kind == "leased")
    artists = order.replace("c", "")
    last_artist = max(order.rfind("A"), order.rfind("B"))
    print(f"\nlease order once both artists had submitted: {order[:last_artist + 4]}")
    assert artists.count("A") >= 3 and artists.count("B") == 5  # at most 2 of A's leased before B existed
    # interleaved: each artist's first lease comes before the other's last, no long runs of one
    assert artists.index("A") < artists.rindex("B") and artists.index("B") < artists.rindex("A")
    assert _longest_run(artists[:2 * min(artists.count("A"), artists.count("B"))]) <= 2, artists
    # artists go ahead, and the commit bake still gets its share (1 lease per 10 of each artist)
    assert 1 <= order[:last_artist].count("c") <= 2, order
