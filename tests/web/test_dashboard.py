"""The dashboard (web/, served at / by the scheduler) in real headless Chromium (Debian's
``chromium`` driven by playwright-core: web/tests/driver.mjs) against a real farm: uvicorn,
SQLite, a repository watcher, real C++ workers (``bakefarm-worker run``), tiny zones.

One farm for the module (tests run in order and build on it): the watcher bakes and checks in
the repository's zone, an artist bakes a region of it; then every page renders that data (a
screenshot of each under the pytest basetemp, checked to be not blank; axe-core finds no serious
or critical violation; no horizontal scrolling at 1280x800 and 400 px wide), a job that finishes
appears on the bake page without a reload (the latency the page saw is printed, not asserted),
cancel needs the right token, and a worker killed with SIGKILL shows as lost after its lease.
Every wait is generous and nothing is timed."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "farm"))
sys.path.insert(0, str(REPO / "scheduler" / "tests"))

import vcskit  # noqa: E402
from farmkit import (  # noqa: E402
    SUBMIT_TOKEN,
    WORKER_TOKEN,
    ThreadServer,
    make_settings,
    make_zone,
    submit_zone,
    submitter,
    wait_bake,
    wait_until,
)

VIEWER_TOKEN = "viewer-secret-dashboard"
WEB = REPO / "web"
CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
LEASE_S = 10.0
WAIT = 180.0  # seconds: generous, the machine runs the whole test suite beside us
PAGES = {"farm": "#/farm", "bakes": "#/bakes", "commits": "#/commits", "artists": "#/artists", "results": "#/results",
         "results-harbour": "#/results/accuracy-harbour-noon"}


def _worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


class Browser:
    """web/tests/driver.mjs: one JSON command a line."""

    def __init__(self, log: Path):
        self.log = open(log, "ab")
        self.proc = subprocess.Popen(["node", str(WEB / "tests" / "driver.mjs")], cwd=WEB, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.log, text=True,
                                     env={**os.environ, "CHROMIUM": CHROMIUM})
        self.lock = threading.Lock()

    def __call__(self, op: str, **kw):
        with self.lock:
            self.proc.stdin.write(json.dumps({"op": op, **kw}) + "\n")
            self.proc.stdin.flush()
            line = self.proc.stdout.readline()
        if not line:
            raise AssertionError(f"the browser driver exited ({self.proc.poll()}): see {self.log.name}")
        out = json.loads(line)
        if not out["ok"]:
            raise AssertionError(f"{op} {kw}: {out['error']}")
        return out["value"]

    def close(self):
        try:
            self("close")
        except (AssertionError, OSError, ValueError):
            pass
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=30)
        self.log.close()


class DashFarm:
    def __init__(self, tmp: Path):
        from bakefarm.vcs.config import VcsConfig

        self.tmp = tmp
        self.remote, self.work = vcskit.make_remote(tmp, zones=("harbour",))
        vcs = VcsConfig.for_data_dir(tmp / "farm", "file://" + str(self.remote), author_name=vcskit.FARM_NAME,
                                     author_email=vcskit.FARM_EMAIL, samples=4, poll_interval_s=3600)
        self.settings = make_settings(tmp, f"sqlite:///{tmp / 'farm.db'}", viewer_token=VIEWER_TOKEN,
                                      lease_seconds=LEASE_S, heartbeat_interval_s=1.0, blocklist_after=2)
        self.server = ThreadServer(self.settings, vcs)
        self.url = self.server.url
        self.workers: dict[str, subprocess.Popen] = {}

    def start_worker(self, name: str) -> subprocess.Popen:
        cache = self.tmp / f"cache-{name}"
        cache.mkdir(exist_ok=True)
        p = subprocess.Popen([str(_worker_exe()), "run", "--server", self.url, "--name", name, "--cache", str(cache),
                              "--threads", "1", "--wait", "1", "--backoff-max", "1"],
                             env={**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN},
                             stdout=open(self.tmp / f"{name}.log", "ab"), stderr=subprocess.STDOUT)
        self.workers[name] = p
        return p

    def stop_worker(self, name: str, sig=signal.SIGTERM):
        p = self.workers.pop(name)
        if p.poll() is None:
            p.send_signal(sig)
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=30)

    def status(self) -> dict:
        return httpx.get(self.url + "/api/v1/vcs/status", timeout=60).json()

    def stop(self):
        for name in list(self.workers):
            self.stop_worker(name)
        self.server.stop()


@pytest.fixture(scope="module")
def dash(tmp_path_factory, worker):
    assert (WEB / "dist" / "index.html").is_file(), "web/dist is not built: run make setup"
    assert Path(CHROMIUM).exists(), f"no Chromium at {CHROMIUM}: apt-get install chromium (make setup does)"
    tmp = tmp_path_factory.mktemp("dashboard")
    mp = pytest.MonkeyPatch()
    mp.setenv("BAKEFARM_HISTORY_INTERVAL_S", "1")  # the Farm page's last hour: a sample a second
    f = DashFarm(tmp)
    f.start_worker("w1")
    try:
        # the watcher's first fetch sees the zone: every product is baked and checked in
        st = wait_until(lambda: (s := f.status())["checkins"] and s, timeout=WAIT, what="the first check-in")
        f.checkin = st["checkins"][-1]
        assert f.checkin["commit"], st
        # an artist bakes a region of the zone onto the checked-in commit
        f.artist_token = f.server.state.farm.add_artist("ana")
        from bakefarm.farm_cli import bake_request, upload_inputs, zone_files
        from bakefarm.zones import load_zone

        zone = load_zone(f.work / "zones" / "harbour")
        files = zone_files(zone, None)
        with httpx.Client(base_url=f.url + "/api/v1", headers={"Authorization": f"Bearer {f.artist_token}"},
                          timeout=60) as c:
            upload_inputs(c, files)
            body = bake_request("harbour", None, "ao", files, region=[-4.0, -4.0, 4.0, 4.0],
                                base_commit=f.checkin["commit"])
            r = c.post("/bakes", json=body)
            assert r.status_code in (200, 201), r.text
            f.artist_bake = r.json()["bake_id"]
        assert wait_bake(f.url, f.artist_bake, timeout=WAIT)["state"] == "done"
        f.browser = Browser(tmp / "browser.log")
        f.shots = tmp / "screenshots"
        f.shots.mkdir()
        yield f
    finally:
        if getattr(f, "browser", None) is not None:
            f.browser.close()
        f.stop()
        mp.undo()


def _not_blank(png: Path) -> None:
    import numpy as np
    from PIL import Image

    a = np.asarray(Image.open(png).convert("L"), dtype=np.float32)
    assert a.shape[0] >= 200 and a.shape[1] >= 200, (png, a.shape)
    dark = float((a < 128).mean())
    assert a.std() > 10 and 0.005 < dark < 0.9, f"{png} looks blank (std {a.std():.1f}, dark {dark:.3f})"


def _set_token(b: Browser, token: str) -> None:
    b("fill", selector="#token", value=token)
    b("click", selector="#token-form button[type=submit]")
    b("waitForFunction", expr="document.getElementById('live').dataset.state === 'on'", timeout=WAIT * 1000)


def _check_page(b: Browser, dash: DashFarm, name: str, ready: str) -> None:
    for width, height in ((1280, 800), (400, 800)):
        b("viewport", width=width, height=height)
        b("waitFor", selector=ready, timeout=WAIT * 1000)
        png = dash.shots / f"{name}-{width}.png"
        b("screenshot", path=str(png))
        _not_blank(png)
        overflow = b("evaluate", expr="document.documentElement.scrollWidth - window.innerWidth")
        assert overflow <= 1, f"{name} at {width} px scrolls sideways by {overflow} px"
    b("viewport", width=1280, height=800)
    bad = [v for v in b("axe") if v["impact"] in ("serious", "critical")]
    assert not bad, f"{name}: {json.dumps(bad, indent=1)}"
    html = b("evaluate", expr="document.documentElement.outerHTML + location.href")
    for secret in (VIEWER_TOKEN, SUBMIT_TOKEN, WORKER_TOKEN, dash.artist_token):
        assert secret not in html


def test_every_page_renders_the_live_farm(dash):
    b = dash.browser
    b("goto", url=dash.url + "/")
    _set_token(b, VIEWER_TOKEN)
    commit_bake = next(iter(dash.checkin["bakes"].values()))["handle"]
    checks = {
        "farm": "[data-worker-state]",
        "bakes": f"a[href='#/bakes/{dash.artist_bake}']",
        "commits": "ol.timeline li .trailers table",
        "artists": "svg.map rect",
        "results": ".doc table",
        "results-harbour": ".doc img",
    }
    for name, ready in checks.items():
        b("goto", url=dash.url + "/" + PAGES[name])
        _check_page(b, dash, name, ready)
    # the charts of docs/results/ are in the build and load
    assert b("evaluate", expr="[...document.querySelectorAll('.doc img')].every(i => i.complete && i.naturalWidth > 0)")
    b("goto", url=dash.url + "/#/artists")
    b("waitFor", selector="svg.map rect", timeout=WAIT * 1000)
    text = b("evaluate", expr="document.body.innerText")
    assert "ana" in text and "harbour" in text
    b("goto", url=f"{dash.url}/#/bakes/{commit_bake}")
    _check_page(b, dash, "bake", "li[data-job][data-state=done]")
    # each level's picture from its landed tiles
    b("waitFor", selector="canvas[data-level-preview='0'][data-landed]", timeout=WAIT * 1000)
    landed, total = b("evaluate", expr="document.querySelector(\"canvas[data-level-preview='0']\").dataset.landed"
                      ).split("/")
    assert landed == total and int(total) >= 1
    # the canvas grid (above 1,500 jobs; forced here): every job a square, the counts in words
    jobs = len(b("evaluate", expr="[...document.querySelectorAll('li[data-job]')].map(l => l.dataset.job)"))
    b("evaluate", expr="window.__bakefarmGrid = 'canvas', 1")
    b("goto", url=f"{dash.url}/#/bakes")
    b("goto", url=f"{dash.url}/#/bakes/{commit_bake}")
    b("waitFor", selector="canvas.jobgrid[data-done]", timeout=WAIT * 1000)
    _check_page(b, dash, "bake-canvas", "canvas.jobgrid[data-done]")
    counts = b("evaluate", expr="[...document.querySelectorAll('canvas.jobgrid')].map(c => [+c.dataset.done, "
                                "+c.dataset.jobs])")
    assert sum(d for d, _ in counts) == sum(n for _, n in counts) == jobs, counts
    assert b("evaluate", expr="document.querySelectorAll('li[data-job]').length") == 0
    b("evaluate", expr="delete window.__bakefarmGrid, 1")
    b("goto", url=f"{dash.url}/#/bakes")
    b("goto", url=f"{dash.url}/#/bakes/{commit_bake}")
    b("waitFor", selector="li[data-job][data-state=done]", timeout=WAIT * 1000)
    b("click", selector="#view")  # the bake links to its viewer
    b("waitFor", selector="#probe-value[data-values]", timeout=WAIT * 1000)
    b("goto", url=dash.url + "/#/commits")
    b("waitFor", selector="ol.timeline li .trailers table", timeout=WAIT * 1000)
    text = b("evaluate", expr="document.body.innerText")
    assert dash.checkin["commit"][:12] in text and dash.checkin["source_commit"][:12] in text
    assert f"Bakefarm-Source-Commit\t{dash.checkin['source_commit']}" in text, text
    b("goto", url=dash.url + "/#/farm")
    b("waitFor", selector="[data-worker-state=online], [data-worker-state=busy]", timeout=WAIT * 1000)
    assert "w1" in b("evaluate", expr="document.body.innerText")
    # the last hour from the scheduler's history (uPlot canvases), the jobs done so far in it
    with submitter(dash.url) as c:
        done = sum(b_["progress"]["done"] for b_ in c.get("/bakes").json())
    b("waitFor", selector="#chart-depth[data-ready] canvas", timeout=WAIT * 1000)
    b("waitFor", selector="#chart-rate[data-ready] canvas", timeout=WAIT * 1000)
    shown = int(b("evaluate", expr="document.querySelector('[data-metric=done-hour]').textContent"))
    assert shown == done, (shown, done)
    assert int(b("evaluate", expr="document.getElementById('chart-depth').dataset.ready")) >= 2
    assert f"{done} jobs done" in b("evaluate", expr="document.querySelector('[data-summary=chart-rate]').textContent")
    logs = " ".join(b("console"))
    for secret in (VIEWER_TOKEN, dash.artist_token):
        assert secret not in logs
    assert not [u for u in b("requests") if VIEWER_TOKEN in u]


def test_the_viewer_s_probe_equals_bakefarm_sample_at_random_positions(dash):
    import numpy as np

    b = dash.browser
    bake_id = dash.checkin["bakes"]["harbour/noon/irradiance"]["handle"]
    with submitter(dash.url) as c:
        d = c.get(f"/bakes/{bake_id}").json()
    texture = Path(d["result_dir"]) / "irradiance.exr"
    b("goto", url=f"{dash.url}/#/viewer/{bake_id}")
    _check_page(b, dash, "viewer", "#probe-value[data-values]")
    from bakefarm.sampler import ZoneTexture

    t = ZoneTexture.open(texture)
    x0, z0, x1, z1 = t.bounds
    hs = t.heights
    rng = np.random.default_rng(20261224)
    pts = np.column_stack([rng.uniform(x0, x1, 20), rng.uniform(hs[0] - 1.0, hs[-1] + 1.0, 20),
                           rng.uniform(z0, z1, 20)])
    pts = np.round(pts, 4)  # the same decimal text on both sides
    (dash.tmp / "points.txt").write_text("".join(f"{x} {y} {z}\n" for x, y, z in pts))
    out = subprocess.run([str(Path(sys.executable).parent / "bakefarm"), "sample", "--points",
                          str(dash.tmp / "points.txt"), str(texture)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines() if line and not line.startswith("#")]
    assert len(rows) == 20
    worst = 0.0
    for (x, y, z), row in zip(pts, rows, strict=True):
        want = [float(v) for v in row[3:-1]]
        for sel, v in (("#probe-x", x), ("#probe-y", y), ("#probe-z", z)):
            b("fill", selector=sel, value=str(v))
        got = json.loads(b("evaluate", expr="document.getElementById('probe-value').dataset.values"))
        assert len(got) == len(want)
        for g, w in zip(got, want, strict=True):
            rel = abs(g - w) / max(abs(w), 1e-6)
            worst = max(worst, rel)
            assert rel <= 1e-3, f"at {(x, y, z)}: the viewer says {got}, bakefarm sample {want}"
    print(f"\nviewer probe vs bakefarm sample, 20 positions: worst relative difference {worst:.2e}")
    # the 3D view (three.js, WebGL): a click on the ground moves the probe there; its value is the lookup's
    b("fill", selector="#probe-y", value="2.5")
    b("click", selector="#show3d")
    b("waitFor", selector="#view3d[data-ready] canvas", timeout=WAIT * 1000)
    # the zone's own meshes (the glTF the bake baked, from the blob store), not a terrain
    assert b("evaluate", expr="document.getElementById('view3d').dataset.meshes") == "1"
    assert int(b("evaluate", expr="document.getElementById('view3d').dataset.vertices")) >= 4
    # the map (and its overlays) as a plane at the scrubber's height
    assert b("evaluate", expr="document.getElementById('view3d').dataset.plane").split()[1] == "0.6"
    before = b("evaluate", expr="document.getElementById('view3d').dataset.probe")
    b("click", selector="#view3d canvas")
    b("waitForFunction", expr=f"document.getElementById('view3d').dataset.probe !== {json.dumps(before)}",
      timeout=WAIT * 1000)
    x, y, z = (float(b("evaluate", expr=f"document.getElementById('{i}').value"))
               for i in ("probe-x", "probe-y", "probe-z"))
    assert x0 <= x <= x1 and z0 <= z <= z1 and y == 2.5
    got = json.loads(b("evaluate", expr="document.getElementById('probe-value').dataset.values"))
    out = subprocess.run([str(Path(sys.executable).parent / "bakefarm"), "sample", str(texture), str(x), str(y),
                          str(z)], capture_output=True, text=True, timeout=300)
    want = [float(kv.split("=")[1]) for kv in out.stdout.split() if not kv.startswith("lod=")]
    assert all(abs(g - w) <= 1e-3 * max(abs(w), 1e-6) for g, w in zip(got, want, strict=True)), (got, want)
    _check_page(b, dash, "viewer-3d", "#view3d[data-ready] canvas")


def test_the_viewer_s_layers_section_and_compare(dash):
    b = dash.browser
    ao = dash.checkin["bakes"]["harbour/ao"]["handle"]
    b("goto", url=f"{dash.url}/#/viewer/{ao}")
    b("waitFor", selector="#probe-value[data-values]", timeout=WAIT * 1000)
    layers = b("evaluate", expr="[...document.querySelectorAll('nav[aria-label=\"Layers of this zone\"] li')]"
                                ".map(li => li.textContent)")
    assert {"ao", "height", "irradiance noon", "irradiance dusk"} <= set(layers), layers
    # the height map and the light as overlays over the AO map, with their opacity
    b("click", selector="#overlay-height")
    b("waitFor", selector="canvas[data-overlay=height][data-drawn]", timeout=WAIT * 1000)
    b("click", selector="#overlay-irradiance-noon")
    b("waitFor", selector="canvas[data-overlay=irradiance-noon][data-drawn]", timeout=WAIT * 1000)
    b("evaluate", expr="(() => { const r = document.getElementById('overlay-height-opacity'); r.value = '0.3'; "
                       "r.dispatchEvent(new Event('input')); return 1; })()")
    opacity = b("evaluate", expr="getComputedStyle(document.querySelector('canvas[data-overlay=height]')).opacity")
    assert opacity == "0.3", opacity
    _check_page(b, dash, "viewer-overlays", "canvas[data-overlay=irradiance-noon][data-drawn]")
    # the artist's region bake of the same product is there to compare with
    b("evaluate", expr=f"(() => {{ const s = document.getElementById('compare'); s.value = '{dash.artist_bake}'; "
                       "s.dispatchEvent(new Event('change')); return 1; })()")
    b("waitForFunction", expr="document.getElementById('probe-other').textContent.startsWith('compared bake')",
      timeout=WAIT * 1000)
    b("fill", selector="#line-bx", value="0")
    b("press", selector="#line-bx", key="Enter")
    _check_page(b, dash, "viewer-compare", "#probe-other")


def test_a_job_that_finishes_shows_on_the_bake_page_without_a_reload(dash):
    b = dash.browser
    dash.stop_worker("w1")  # nothing bakes until the page watches
    zone = make_zone(dash.tmp / "live", "plaza")
    (bake,) = submit_zone(dash.url, zone, None, ("height",))
    b("goto", url=f"{dash.url}/#/bakes/{bake['bake_id']}")
    b("waitFor", selector="li[data-job][data-state=queued]", timeout=WAIT * 1000)
    b("waitForFunction", expr="document.getElementById('live').dataset.state === 'on'", timeout=WAIT * 1000)
    b("evaluate", expr="window.__bakefarmLoads = performance.getEntriesByType('navigation').length, 1")
    dash.start_worker("w2")
    b("waitFor", selector="li[data-job][data-state=done]", timeout=WAIT * 1000)
    b("waitForFunction", expr="document.querySelectorAll('li[data-job][data-state=done]').length === 4",
      timeout=WAIT * 1000)
    assert b("evaluate", expr="window.__bakefarmLoads") == 1  # the same document: no reload
    # the level's picture filled in as the jobs landed (refetched on the events, same document)
    b("waitForFunction", expr="document.querySelector(\"canvas[data-level-preview='0']\").dataset.landed === '4/4'",
      timeout=WAIT * 1000)
    lat = b("evaluate", expr="window.__bakefarmLatencies")
    print(f"\ndashboard: job done -> shown on the bake page: {', '.join(f'{x} ms' for x in lat)}")
    (dash.tmp / "latency.json").write_text(json.dumps(lat))
    png = dash.shots / "bake-live.png"
    b("screenshot", path=str(png))
    _not_blank(png)
    assert wait_bake(dash.url, bake["bake_id"], timeout=WAIT)["state"] == "done"


def test_cancel_needs_a_token_that_may_cancel(dash):
    b = dash.browser
    dash.stop_worker("w2")
    zone = make_zone(dash.tmp / "cancel", "square")
    (bake,) = submit_zone(dash.url, zone, None, ("height",))
    b("goto", url=f"{dash.url}/#/bakes/{bake['bake_id']}")
    b("click", selector="#cancel")
    b("waitFor", selector="p.error", timeout=WAIT * 1000)
    err = b("evaluate", expr="document.querySelector('p.error').textContent")
    assert "403" in err and "viewer" in err, err
    _set_token(b, SUBMIT_TOKEN)
    b("goto", url=f"{dash.url}/#/bakes/{bake['bake_id']}")
    b("click", selector="#cancel")
    b("waitFor", selector="p[role=status]", timeout=WAIT * 1000)
    with submitter(dash.url) as c:
        assert c.get(f"/bakes/{bake['bake_id']}").json()["state"] == "cancelled"
    _set_token(b, VIEWER_TOKEN)


def test_a_worker_blocklisted_on_a_bake_shows_in_the_workers_list(dash):
    """A worker (this test, speaking the protocol) fails two jobs of a bake: the farm keeps it off
    the bake (blocklist_after 2) and off those jobs; a second registered worker keeps the jobs
    takeable meanwhile (else the farm fails them: no worker may take them)."""
    b = dash.browser
    zone = make_zone(dash.tmp / "flaky", "yard")
    (bake,) = submit_zone(dash.url, zone, None, ("height",))
    with httpx.Client(base_url=dash.url + "/api/v1", timeout=60) as c:
        def register(name):
            r = c.post("/workers/register", json={"name": name, "hostname": "test", "version": "test", "threads": 1},
                       headers={"Authorization": f"Bearer {WORKER_TOKEN}"})
            assert r.status_code == 201, r.text
            return r.json()["worker_id"], {"Authorization": f"Bearer {r.json()['session_token']}"}

        wid, session = register("w-flaky")
        idle, idle_session = register("w-idle")
        failed = []
        for _ in range(2):
            lease = c.post(f"/workers/{wid}/lease", headers=session).json()
            failed.append(lease["job"]["job_id"])
            r = c.post(f"/leases/{lease['lease_id']}/failure", json={"message": "the test fails it"}, headers=session)
            assert r.status_code == 200, r.text
        shown = {w["worker_id"]: w for w in c.get("/workers").json()}
        assert shown[wid]["blocklisted_bakes"] == [bake["bake_id"]] and shown[wid]["excluded_jobs"] == failed
        assert shown[idle]["blocklisted_bakes"] == [] and shown[idle]["excluded_jobs"] == []
        b("goto", url=dash.url + "/#/farm")
        b("waitFor", selector=f"[data-blocklist='{wid}'] a[href='#/bakes/{bake['bake_id']}']", timeout=WAIT * 1000)
        _check_page(b, dash, "farm-blocklist", f"[data-blocklist='{wid}']")
        for w, h in ((wid, session), (idle, idle_session)):
            assert c.post(f"/workers/{w}/sign-off", headers=h).status_code == 204
    with submitter(dash.url) as c:
        assert c.post(f"/bakes/{bake['bake_id']}/cancel").status_code in (200, 409)  # 409: ended meanwhile


def test_a_worker_killed_with_sigkill_shows_as_lost_after_its_lease(dash):
    b = dash.browser
    dash.start_worker("w3")
    b("goto", url=dash.url + "/#/farm")
    b("waitForFunction", expr="[...document.querySelectorAll('tr')].some(r => r.textContent.includes('w3') && "
                              "/online|busy/.test(r.textContent))", timeout=WAIT * 1000)
    dash.stop_worker("w3", signal.SIGKILL)
    b("waitForFunction", expr="[...document.querySelectorAll('tr')].some(r => r.textContent.includes('w3') && "
                              "r.querySelector('[data-worker-state=lost]'))", timeout=WAIT * 1000)
    png = dash.shots / "farm-lost.png"
    b("screenshot", path=str(png))
    _not_blank(png)
