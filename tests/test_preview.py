"""``bakefarm preview`` (issue 11): an artist's uncommitted edit, baked on the farm, back in the clone.

Real parts throughout (tests/previewkit.py): a bare remote, the team's clone and artists' clones
made with the git CLI; a farm watching the remote (uvicorn, SQLite, the repository watcher at
preview quality) with two real C++ workers; the CLI run as a child process inside an artist's
clone (one test runs it in this process to watch its file writes).  The tests share the farm and
run in order; each artist works in their own clone.
"""

from __future__ import annotations

import hashlib
import json
import queue
import re
import signal
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
from previewkit import (
    BAKEFARM,
    ZONE,
    PreviewFarm,
    bakefarm,
    cli_env,
    head_bytes,
    move_building,
    preview,
    preview_process,
    set_sun,
    status,
    tree_bytes,
    worker_exe,
)
from vcskit import git

NOON_TEX = "baked/harbour/noon/irradiance.exr"
NOON_MANIFEST = "baked/harbour/noon/manifest.json"


@pytest.fixture(scope="module")
def pf(tmp_path_factory):
    exe = worker_exe()
    if not exe.exists() or subprocess.run([str(exe), "run", "--help"], capture_output=True).returncode != 0:
        pytest.fail(f"{exe} is missing or has no 'run' command (run make build)")
    tmp = tmp_path_factory.mktemp("previewfarm")
    f = PreviewFarm(tmp, f"sqlite:///{tmp / 'farm.db'}")
    try:
        yield f
    finally:
        f.close()


def _one_line(r: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    return lines[0]


def _baked_at_head(clone: Path) -> dict[str, bytes]:
    names = git(clone, "ls-tree", "-r", "--name-only", "HEAD", "baked").splitlines()
    return {n: head_bytes(clone, n) for n in names}


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


# --------------------------------------------------------------------------- no farm needed / bad input


def test_outside_a_clone_no_token_and_an_unreachable_farm_are_one_line(pf, tmp_path):
    r = preview_process(tmp_path, url=pf.url)
    assert r.returncode == 1
    assert "is not inside a git clone of the asset repository" in _one_line(r)
    clone = pf.artist("una")
    set_sun(clone, 170.0)
    r = preview_process(clone, url=None)
    assert r.returncode == 2 and "no token" in _one_line(r) and "BAKEFARM_ARTIST_TOKEN" in r.stderr
    r = preview(clone, url="http://127.0.0.1:9")
    assert r.returncode == 1
    assert "cannot reach the scheduler at http://127.0.0.1:9" in _one_line(r)
    # the artist token comes before the submit token: a wrong one is refused, and named
    r = preview(clone, url=pf.url, env={"BAKEFARM_ARTIST_TOKEN": "not-a-token-at-all"})
    assert r.returncode == 1 and "BAKEFARM_ARTIST_TOKEN" in _one_line(r) and "HTTP 401" in r.stderr
    r = preview(clone, "--token", "not-a-token-either", url=pf.url)
    assert r.returncode == 1 and "HTTP 401" in _one_line(r)
    r = preview(clone, "--region", "1,2,3", url=pf.url)
    assert r.returncode == 2 and "expected x0,z0,x1,z1" in _one_line(r)


def test_nothing_changed_says_so_and_exits_0(pf):
    clone = pf.artist("nils")
    r = preview(clone, url=pf.url)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("nothing changed: the working copy matches the check-in at HEAD")
    assert "no zone has an edit" in r.stdout
    # an edit that changes no input (a comment, an untracked file beside the zone) bakes nothing
    toml = clone / "zones" / ZONE / "zone.toml"
    toml.write_text("# lighting artist was here\n" + toml.read_text())
    (clone / "zones" / ZONE / "notes.txt").write_text("todo: move the crane\n")
    (clone / "README.md").write_text("edited\n")
    r = preview(clone, url=pf.url)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("nothing changed") and f"({ZONE})" in r.stdout
    assert not [b for b in pf.bakes() if b["source"] == "artist"]  # nothing was submitted


@pytest.mark.parametrize("broken", ["toml", "gltf"])
def test_invalid_toml_or_gltf_is_the_validate_line_before_any_upload(pf, broken):
    clone = pf.artist(f"val-{broken}")
    if broken == "toml":
        path = clone / "zones" / ZONE / "lighting" / "noon.toml"
        path.write_text(path.read_text().replace("elevation = 35.0", 'elevation = "high"'))
    else:
        move_building(clone, 4.0, 4.0)  # a new, valid file of the same edit...
        path = clone / "zones" / ZONE / "geometry" / "ground.glb"
        path.write_bytes(b"glTF" + path.read_bytes()[4:40])  # ...and a truncated one
    good = clone / "zones" / ZONE / "geometry" / "building.glb"
    validate = bakefarm(clone, "validate", f"zones/{ZONE}")
    assert validate.returncode == 2
    r = preview_process(clone, url=pf.url)
    assert r.returncode == 2
    assert _one_line(r) == _one_line(validate)
    assert _one_line(r).startswith(f"bakefarm: error: zones/{ZONE}/")
    shas = [_sha(path.read_bytes())] + ([_sha(good.read_bytes())] if broken == "gltf" else [])
    assert pf.missing(shas) == shas  # nothing was uploaded


# --------------------------------------------------------------------------- a preview


def test_preview_writes_the_result_atomically_marked_as_a_preview_and_leaves_the_sources(pf, monkeypatch,
                                                                                          capsys):
    """In this process, to see every rename: each file goes to a temporary file in its own folder
    and is renamed over the checked-in one, the manifest last."""
    import os

    from bakefarm.cli import main

    clone = pf.artist("ada")
    set_sun(clone, 200.0)
    sources = tree_bytes(clone, "zones")
    before = _baked_at_head(clone)
    replaced: list[tuple[str, str]] = []
    real_replace = os.replace

    def recording_replace(src, dst, *a, **kw):
        replaced.append((str(src), str(dst)))
        return real_replace(src, dst, *a, **kw)

    monkeypatch.setattr(os, "replace", recording_replace)
    for k, v in cli_env(pf.url).items():
        monkeypatch.setenv(k, v)
    monkeypatch.chdir(clone)
    assert main(["preview"]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert lines[0] == "changed: harbour/noon/irradiance: its inputs differ from the check-in baked from " \
                       f"{git(pf.remote, 'rev-list', '--max-parents=0', 'main')[:12]}"
    assert len([ln for ln in lines if ln.startswith("changed:")]) == 1  # dusk, ao and height are as checked in
    assert re.search(r"^uploaded 1 file, \d+ bytes \(3 already on the farm\)$", out, re.M), out
    assert "preview harbour: 0/1 bakes landed" in err and "ETA" in err  # plain progress lines: not a terminal

    folder = clone / "baked" / ZONE / "noon"
    into = [(s, d) for s, d in replaced if Path(d).parent == folder]
    assert [Path(d).name for _, d in into] == ["irradiance.exr", "irradiance_contact.png",
                                               "irradiance_section.png", "manifest.json"]
    assert all(Path(s).parent == folder and Path(s).name != Path(d).name for s, d in into)
    assert not [p for p in folder.iterdir() if p.name not in ("irradiance.exr", "irradiance_contact.png",
                                                               "irradiance_section.png", "manifest.json")]

    manifest = json.loads((clone / NOON_MANIFEST).read_text())
    entry = manifest["products"]["irradiance"]
    bake_id = entry["local_preview"]["bake_id"]
    assert entry["local_preview"] == {"base_commit": git(clone, "rev-parse", "HEAD"), "region": None,
                                      "quality": "preview", "bake_id": bake_id,
                                      "submitted_by": entry["local_preview"]["submitted_by"]}
    assert entry["inputs"]["quality"] == "preview" and entry["inputs"]["tod"] == "noon"
    # the bytes are the farm's result, as the manifest says
    import httpx

    detail = httpx.get(f"{pf.url}/api/v1/bakes/{bake_id}").json()
    assert detail["source"] == "artist" and detail["state"] == "done"
    outputs = {o["path"]: o["sha256"] for o in detail["outputs"]}
    tex = (clone / NOON_TEX).read_bytes()
    assert _sha(tex) == outputs["irradiance.exr"] == entry["files"]["irradiance.exr"]
    assert tex != before[NOON_TEX]
    # the sources are untouched; git sees only the artist's edit
    assert tree_bytes(clone, "zones") == sources
    assert status(clone) == [" M zones/harbour/lighting/noon.toml"]
    added = git(clone, "add", "-A", "--dry-run").splitlines()
    assert added == ["add 'zones/harbour/lighting/noon.toml'"]
    assert {n for n, b in _baked_at_head(clone).items()} == set(before)

    # the difference picture and its summary line, checked against the two textures
    from bakefarm.sampler import ZoneTexture

    old_path = clone / ".git" / "before.exr"
    old_path.write_bytes(before[NOON_TEX])
    old, new = ZoneTexture.open(old_path), ZoneTexture.open(clone / NOON_TEX)
    def luminance(level):
        rgb = level[..., :3].astype(np.float64)
        return 0.2126 * rgb[..., 0] + 0.7152 * rgb[..., 1] + 0.0722 * rgb[..., 2]

    best = (0.0, None)
    for k, (a, b) in enumerate(zip(old.levels, new.levels, strict=True)):
        d = np.where((a[..., 3] >= 0.5) & (b[..., 3] >= 0.5), luminance(b) - luminance(a), 0.0)
        iz, ix = np.unravel_index(int(np.argmax(np.abs(d))), d.shape)
        if abs(d[iz, ix]) > abs(best[0]):
            best = (float(d[iz, ix]), (k, -32 + (ix + 0.5) * 2 ** (k + 1), -32 + (iz + 0.5) * 2 ** (k + 1),
                                       float(luminance(a)[iz, ix])))
    delta, (level, x, z, was) = best
    summary = next(ln for ln in lines if ln.startswith("harbour noon irradiance: largest change"))
    assert summary.startswith(f"harbour noon irradiance: largest change {delta:+.4g} W/m^2 "
                              f"({100 * delta / abs(was):+.1f} %) at x {x:.4g}, y {[1.0, 4.0, 10.0][level]:.4g}, "
                              f"z {z:.4g} (level {level})"), summary
    pictures = clone / ".git" / "bakefarm" / "preview" / ZONE / "noon"
    for name in ("irradiance_diff_contact.png", "irradiance_diff_section.png"):
        assert (pictures / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (pictures / "irradiance_summary.txt").read_text().strip() == summary.split("; pictures in")[0]


def test_a_second_preview_of_the_same_edit_uploads_nothing_and_final_replaces_preview(pf):
    clone = pf.artist("ben")
    move_building(clone, 8.0, -6.0)
    size = (clone / "zones" / ZONE / "geometry" / "building.glb").stat().st_size
    r = preview(clone, "--tod", "noon", "--products", "irradiance", "--quality", "final", url=pf.url)
    assert r.returncode == 0, r.stderr
    assert f"uploaded 1 file, {size} bytes (3 already on the farm)" in r.stdout
    wrote = [ln for ln in r.stdout.splitlines() if ln.startswith(f"wrote {NOON_TEX}")]
    assert [re.search(r"\((\w+) quality", ln)[1] for ln in wrote] == ["preview", "final"]
    entry = json.loads((clone / NOON_MANIFEST).read_text())["products"]["irradiance"]
    assert entry["local_preview"]["quality"] == "final" and entry["inputs"]["quality"] == "final"
    first = (clone / NOON_TEX).read_bytes()
    r = preview(clone, "--tod", "noon", "--products", "irradiance", "--quality", "final", url=pf.url)
    assert r.returncode == 0, r.stderr
    assert "uploaded 0 files, 0 bytes (4 already on the farm)" in r.stdout
    assert r.stdout.count("(the farm has these inputs: reusing that bake)") == 2
    assert (clone / NOON_TEX).read_bytes() == first  # same inputs, same bytes


def test_discard_restores_the_check_in_removes_preview_only_files_and_keeps_the_edits(pf):
    clone = pf.artist("cleo")
    set_sun(clone, 100.0)
    lighting = clone / "zones" / ZONE / "lighting"
    (lighting / "evening.toml").write_text((lighting / "noon.toml").read_text().replace("elevation = 35.0",
                                                                                         "elevation = 8.0"))
    edits = tree_bytes(clone, "zones")
    r = preview(clone, url=pf.url)
    assert r.returncode == 0, r.stderr
    assert "changed: harbour/evening/irradiance: never checked in" in r.stdout
    assert "harbour evening irradiance: new (nothing checked in to compare with)" in r.stdout
    assert (clone / "baked" / ZONE / "evening" / "irradiance.exr").is_file()
    edited = {"?? zones/harbour/lighting/evening.toml", " M zones/harbour/lighting/noon.toml"}
    assert set(status(clone)) == edited
    r = preview(clone, "--list", url=pf.url)
    assert "harbour/evening/irradiance: preview quality" in r.stdout and "harbour/noon/irradiance" in r.stdout

    r = preview(clone, "--discard", url=pf.url)
    assert r.returncode == 0, r.stderr
    assert f"restored {NOON_TEX} (HEAD's version)" in r.stdout
    assert "removed baked/harbour/evening/irradiance.exr (only a preview had it)" in r.stdout
    assert not (clone / "baked" / ZONE / "evening").exists()
    assert tree_bytes(clone, "baked") == _baked_at_head(clone)
    assert tree_bytes(clone, "zones") == edits
    assert set(status(clone)) == edited
    assert not [ln for ln in git(clone, "ls-files", "-v").splitlines() if ln.startswith("S ")]
    assert "bakefarm" not in (clone / ".git" / "info" / "exclude").read_text()
    r = preview(clone, "--discard", url=pf.url)
    assert r.stdout.strip() == "nothing to discard: no preview is in place"


def test_pull_flows_keep_every_edit_and_never_conflict_with_a_preview(pf):
    """(a) --discard then git pull; (b) bakefarm preview --pull with the preview in place; and a
    pull git refuses for the artist's own edit: the previews are put back, nothing is lost."""
    ada, bo, cy = pf.artist("pull-ada"), pf.artist("pull-bo"), pf.artist("pull-cy")
    for clone, azimuth in ((ada, 150.0), (bo, 160.0)):
        set_sun(clone, azimuth)
        r = preview(clone, url=pf.url)
        assert r.returncode == 0, r.stderr
    move_building(cy, -20.0, -20.0)
    r = preview(cy, "--tod", "noon", "--products", "irradiance", url=pf.url)
    assert r.returncode == 0, r.stderr
    kept = {c: (tree_bytes(c, "zones"), tree_bytes(c, "baked")) for c in (ada, bo, cy)}
    old_head = git(ada, "rev-parse", "HEAD")

    move_building(pf.team, 12.0, 12.0)  # someone moves the building: the farm re-bakes every product
    pf.push("move the building")
    checkin = pf.head()
    assert git(pf.remote, "log", "-1", "--format=%ae", checkin) == "farm@bakefarm.test"
    assert "baked/harbour/noon/irradiance.exr" in git(pf.remote, "show", "--name-only", "--format=", checkin)

    # a plain pull with a preview in place: git refuses, nothing changes
    r = subprocess.run(["git", "pull", "-q", "--no-rebase"], cwd=ada, capture_output=True, text=True,
                       env=cli_env(None))
    assert r.returncode != 0 and "would be overwritten" in r.stderr
    assert git(ada, "rev-parse", "HEAD") == old_head
    assert (tree_bytes(ada, "zones"), tree_bytes(ada, "baked")) == kept[ada]

    # (a) discard, then pull: clean
    assert preview(ada, "--discard", url=pf.url).returncode == 0
    r = subprocess.run(["git", "pull", "-q", "--no-rebase"], cwd=ada, capture_output=True, text=True,
                       env=cli_env(None))
    assert r.returncode == 0, r.stderr
    assert git(ada, "rev-parse", "HEAD") == checkin
    assert tree_bytes(ada, "baked") == _baked_at_head(ada)
    noon = "zones/harbour/lighting/noon.toml"
    assert (ada / noon).read_bytes() == kept[ada][0][noon]
    assert (ada / "zones/harbour/geometry/building.glb").read_bytes() == \
        (pf.team / "zones/harbour/geometry/building.glb").read_bytes()
    assert status(ada) == [" M zones/harbour/lighting/noon.toml"]

    # (b) --pull with the preview in place
    r = preview(bo, "--pull", url=pf.url)
    assert r.returncode == 0, r.stderr
    assert "discarded 1 preview before pulling: harbour/noon/irradiance" in r.stdout
    src = git(pf.remote, "rev-parse", f"{checkin}^")
    assert f"harbour/noon/irradiance: the pulled check-in (baked from {src[:12]}) supersedes your preview" \
        in r.stdout
    assert "your edits still differ from the check-in: harbour/noon/irradiance" in r.stdout
    assert git(bo, "rev-parse", "HEAD") == checkin
    assert tree_bytes(bo, "baked") == _baked_at_head(bo)
    assert status(bo) == [" M zones/harbour/lighting/noon.toml"]
    assert (bo / noon).read_bytes() == kept[bo][0][noon]

    # git refuses the pull for cy's own edit of the same file: previews back, nothing lost
    r = preview(cy, "--pull", url=pf.url)
    assert r.returncode == 1
    line = _one_line(r)
    assert "git pull failed" in line and "building.glb" in line and "your previews are back in place" in line
    assert git(cy, "rev-parse", "HEAD") == old_head
    assert (tree_bytes(cy, "zones"), tree_bytes(cy, "baked")) == kept[cy]
    assert status(cy) == [" M zones/harbour/geometry/building.glb"]
    assert "harbour/noon/irradiance" in preview(cy, "--list", url=pf.url).stdout


def _reader(proc: subprocess.Popen) -> queue.Queue:
    q: queue.Queue = queue.Queue()

    def pump():
        for line in proc.stdout:
            q.put(line.rstrip("\n"))
        q.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return q


def _until(q: queue.Queue, seen: list[str], pred, timeout: float = 300.0) -> str:
    import time

    deadline = time.monotonic() + timeout
    while True:
        line = q.get(timeout=max(0.1, deadline - time.monotonic()))
        if line is None:
            raise AssertionError(f"the watch ended: {seen}")
        seen.append(line)
        if pred(line):
            return line


def test_watch_resubmits_on_every_save_debounced_and_cancels_the_previous_run(pf):
    import httpx

    clone = pf.artist("wes")
    err = clone.parent / "wes-watch.stderr"
    with open(err, "wb") as err_file:
        # PYTHONFAULTHANDLER: a SIGABRT (below, if SIGTERM does not end it) prints every thread's stack
        proc = subprocess.Popen([BAKEFARM, "preview", "--watch", "--products", "irradiance"], cwd=clone,
                                stdout=subprocess.PIPE, stderr=err_file, text=True,
                                env={**cli_env(pf.url), "PYTHONFAULTHANDLER": "1"})
    seen: list[str] = []
    try:
        q = _reader(proc)
        _until(q, seen, lambda ln: ln.startswith("watching for saves"))
        pf.freeze()  # the farm's workers stop: the runs stay queued until thawed
        try:
            set_sun(clone, 120.0)
            set_sun(clone, 125.0)  # a burst of saves is one run
            first = _until(q, seen, lambda ln: ln.startswith("queued harbour/noon/irradiance"))
            set_sun(clone, 130.0)
            _until(q, seen, lambda ln: ln.startswith("queued harbour/noon/irradiance") and ln != first)
            _until(q, seen, lambda ln: ln.startswith("cancelled"))
        finally:
            pf.thaw()
        wrote = _until(q, seen, lambda ln: ln.startswith(f"wrote {NOON_TEX}"))
    finally:
        # SIGTERM, which the watch takes as Ctrl-C: a test run started in the background (a CI
        # loop, `make test &`) passes SIGINT ignored to its children, and Python then keeps it so
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGABRT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
            raise AssertionError(f"the watch did not end on SIGTERM; its output: {seen}; "
                                 f"stderr: {err.read_text()[-6000:]}") from None
    queued = [ln for ln in seen if ln.startswith("queued")]
    assert len(queued) == 2, seen
    assert "cancelled 1 bake of the previous run" in seen
    ids = [re.search(r"bake ([0-9a-f]{8})", ln)[1] for ln in queued]
    states = {b["bake_id"][:8]: b["state"] for b in httpx.get(f"{pf.url}/api/v1/bakes").json()}
    assert states[ids[0]] == "cancelled" and states[ids[1]] == "done"
    assert ids[1] in wrote
    entry = json.loads((clone / NOON_MANIFEST).read_text())["products"]["irradiance"]
    assert entry["local_preview"]["bake_id"].startswith(ids[1])
    assert "azimuth = 130.0" in (clone / "zones" / ZONE / "lighting" / "noon.toml").read_text()


def test_progress_is_one_line_rewritten_with_an_eta_on_a_terminal_and_plain_lines_otherwise():
    import io

    from bakefarm.preview.progress import Progress

    now = [100.0]
    rows = [{"bake_id": "a" * 32, "state": "running", "jobs": 3, "progress": {"fraction": 0.25}},
            {"bake_id": "b" * 32, "state": "queued", "jobs": 1, "progress": {"fraction": 0.0}}]
    term = io.StringIO()
    p = Progress(term, tty=True, clock=lambda: now[0])
    p.update("harbour", rows, 0)  # 0.1875 done: the clock starts
    now[0] += 3.0
    rows[0]["progress"]["fraction"] = 0.5
    rows[1]["progress"]["fraction"] = 0.5
    p.update("harbour", rows, 0)  # 0.5 done, 0.3125 in 3 s: 0.5 left takes 4.8 s
    assert term.getvalue().split("\r")[1:] == ["preview harbour: 0/2 bakes landed, 19 %, ETA --",
                                               "preview harbour: 0/2 bakes landed, 50 %, ETA 5 s"]
    assert "\n" not in term.getvalue()
    plain = io.StringIO()
    p = Progress(plain, tty=False, clock=lambda: now[0])
    p.update("harbour", rows, 0)
    p.update("harbour", rows, 0)  # nothing changed state: no line
    rows[1]["state"] = "done"
    p.update("harbour", rows, 1)
    assert plain.getvalue().splitlines() == ["preview harbour: 0/2 bakes landed, 50 %, ETA --",
                                             "preview harbour: 1/2 bakes landed, 50 %, ETA --"]


def test_region_preview_of_a_moved_building_writes_preview_then_final_and_keeps_the_check_in_outside(pf):
    """Texels outside the region's lookup footprint are the checked-in texture's, texels inside it
    a full local `bakefarm bake` of the edited zone's, bit for bit; the request names the base commit."""
    from bakefarm.farm.region import footprint
    from bakefarm.sampler import ZoneTexture

    clone = pf.artist("rhea")
    head = git(clone, "rev-parse", "HEAD")
    checked_in = head_bytes(clone, NOON_TEX)
    move_building(clone, 16.0, -12.0)
    region = [8.0, -20.0, 24.0, -4.0]
    r = preview(clone, "--region", ",".join(f"{v:g}" for v in region), "--tod", "noon", "--products",
                "irradiance", "--quality", "final", url=pf.url)
    assert r.returncode == 0, r.stderr
    wrote = [ln for ln in r.stdout.splitlines() if ln.startswith(f"wrote {NOON_TEX}")]
    assert [re.search(r"\((\w+) quality", ln)[1] for ln in wrote] == ["preview", "final"]
    entry = json.loads((clone / NOON_MANIFEST).read_text())["products"]["irradiance"]
    assert entry["local_preview"]["region"] == region and entry["local_preview"]["base_commit"] == head
    assert entry["local_preview"]["quality"] == "final"
    import httpx

    bake = httpx.get(f"{pf.url}/api/v1/bakes/{entry['local_preview']['bake_id']}").json()
    assert bake["region"] == region and bake["base_commit"] == head and bake["quality"] == "final"

    old_path = clone / ".git" / "checked-in.exr"
    old_path.write_bytes(checked_in)
    # the reference: a full local `bakefarm bake` of the edited zone at the same quality
    full = clone / ".git" / "full-bake"
    r = subprocess.run([BAKEFARM, "bake", str(clone / "zones" / ZONE), "--tod", "noon", "--quality", "final",
                        "--products", "irradiance", "--out", str(full), "--threads", "2", "--no-progress",
                        "--worker", str(worker_exe())], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    old, new = ZoneTexture.open(old_path), ZoneTexture.open(clone / NOON_TEX)
    ref = ZoneTexture.open(full / "irradiance.exr")
    changed_inside = 0
    for k, (a, b, c) in enumerate(zip(old.levels, new.levels, ref.levels, strict=True)):
        fp = footprint(old.bounds, a.shape[0], region)
        outside = np.ones(a.shape[:2], bool)
        outside[fp.y0:fp.y1, fp.x0:fp.x1] = False
        assert outside.any() and not outside.all()
        assert np.array_equal(a[outside], b[outside]), f"level {k}: a texel outside the footprint changed"
        assert np.array_equal(b[~outside], c[~outside]), f"level {k}: a footprint texel differs from a full bake"
        changed_inside += int((a[~outside] != b[~outside]).any(axis=-1).sum())
    assert changed_inside > 0

    # a region outside the zone, and a base commit the farm has never seen: the farm's detail, one line
    r = preview(clone, "--region", "100,100,120,120", "--tod", "noon", "--products", "irradiance", url=pf.url)
    assert r.returncode == 1
    line = _one_line(r)
    assert "region" in line and "-32,-32,32,32" in line and "HTTP 422" in line
    git(clone, "commit", "-q", "-am", "moved the building, not pushed")
    r = preview(clone, "--region", ",".join(f"{v:g}" for v in region), "--tod", "noon", "--products",
                "irradiance", url=pf.url)
    assert r.returncode == 1
    line = _one_line(r)
    assert "base_commit" in line and "HTTP 422" in line
