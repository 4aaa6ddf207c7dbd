"""The chaos driver: a real farm baking a real asset repository while a seeded script breaks it.

One module for the chaos test (tests/farm/test_chaos.py) and the chaos benchmark
(``python -m bakefarm_tools.bench chaos``, tools/bakefarm_tools/bench/chaos.py).

The farm is the real thing: ``bakefarm serve`` (uvicorn) as a child process on a fixed loopback
port, SQLite or PostgreSQL, a local blob store (on a small tmpfs this driver mounts, so that it
can be filled), the watcher inside it watching a bare git remote (``file://``) of example zones
shrunk to a small resolution, and real C++ workers (``bakefarm-worker run``).  While the farm
bakes every zone x time of day of the first commit, a script chosen by a seeded RNG

* kills a worker with SIGKILL while it holds a lease (and starts a replacement),
* kills the scheduler with SIGKILL while jobs are leased, keeps it down until every lease it
  recorded has passed its expiry (the outage is longer than a lease), and restarts it on the
  same port with the same database,
* stops a worker holding a lease with SIGSTOP until the scheduler has expired that lease, then
  sends SIGCONT,
* fills the store's tmpfs while jobs are leased, until an upload or the assembly has hit the
  full disk (the server's or a worker's log says so), then frees it,

and humans push commits to the remote with the git CLI: one whenever a bake ends, and then, from
the moment the last bake assembles, in a tight loop from two clones at once, racing the farm's
check-in, until it is recorded.

Events decide every step (a lease held by the victim, a lease past its expiry in the database,
a log line saying the disk is full, the check-in recorded); the clock only bounds a hang.
The report counts what was done and what came out: attempts per job (from the database), lost
and duplicated results, bakes that never ended, human commits missing from the final branch,
and the baked tree (git blob ids) for the byte-for-byte comparison with a fault-free run.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
from farmkit import BAKEFARM, WORKER_TOKEN, ServeProcess, _free_port

REPO = Path(__file__).resolve().parents[2]
FARM_NAME, FARM_EMAIL = "bakefarm", "bakefarm@chaos.invalid"
TEMPLATE_ENV = {"GIT_AUTHOR_NAME": "Ada Artist", "GIT_AUTHOR_EMAIL": "ada@example.com",
                "GIT_COMMITTER_NAME": "Ada Artist", "GIT_COMMITTER_EMAIL": "ada@example.com",
                "GIT_AUTHOR_DATE": "2024-01-01T12:00:00+00:00", "GIT_COMMITTER_DATE": "2024-01-01T12:00:00+00:00"}
TERMINAL = ("done", "failed", "cancelled")
# what a full disk looks like in a log line of the server or a worker (errno 28, or the words)
DISK_FULL_WORDS = ("No space left", "ENOSPC", "Errno 28", "store is full", "store full", "disk full",
                   "insufficient storage", "Insufficient Storage")


def worker_exe() -> Path:
    return Path(os.environ.get("BAKEFARM_WORKER", REPO / "build/baker-worker/bakefarm-worker"))


def git(cwd, *args, env=None, check=True) -> str:
    r = subprocess.run(["git", *args], cwd=str(cwd), env={**os.environ, **(env or {})}, capture_output=True,
                       text=True, timeout=120)
    if check and r.returncode != 0:
        raise RuntimeError(f"git {' '.join(args)} in {cwd}: {r.stderr.strip()}")
    return r.stdout.strip()


def git_blob_id(data: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


# --------------------------------------------------------------------------- the plan


@dataclass
class ChaosPlan:
    """What to bake and how much to break.  Same plan and seed: the same fault script."""

    zones: tuple[str, ...] = ("harbour", "oldtown")
    tods: tuple[str, ...] = ("dawn", "noon")
    resolution: int = 64
    levels: str = "[1, 4, 16]"
    tile: int = 32
    samples: int = 4
    workers: int = 2
    seed: int = 9
    worker_kills: int = 1
    scheduler_restarts: int = 1
    worker_stops: int = 1
    store_fulls: int = 2  # the first while jobs upload, the second while a bake assembles
    pushes_while_baking: int = 3  # one human push each time a bake ends, up to this many
    push_burst: int = 12  # then pushes in a tight loop racing the check-in, at most this many
    lease_seconds: float = 4.0
    heartbeat_s: float = 0.5
    max_attempts: int = 3
    store_mb: int = 48
    deadline_s: float = 600.0  # only bounds a hang: nothing waits for it

    @property
    def faults(self) -> bool:
        return bool(self.worker_kills + self.scheduler_restarts + self.worker_stops + self.store_fulls
                    + self.pushes_while_baking + self.push_burst)

    def fault_free(self) -> ChaosPlan:
        from dataclasses import replace

        return replace(self, worker_kills=0, scheduler_restarts=0, worker_stops=0, store_fulls=0,
                       pushes_while_baking=0, push_burst=0)

    def products(self) -> set[str]:
        out = set()
        for z in self.zones:
            out |= {f"{z}/{t}/irradiance" for t in self.tods} | {f"{z}/ao", f"{z}/height"}
        return out


def make_template(dest: Path, plan: ChaosPlan) -> Path:
    """A bare repository with one commit (fixed dates: the same commit id every time) holding the
    plan's example zones at its resolution, levels and tile size, only its times of day."""
    from bakefarm_tools.examples import PROCEDURAL_ZONES

    dest = Path(dest)
    work, bare = dest / "template-work", dest / "template.git"
    for p in (work, bare):
        shutil.rmtree(p, ignore_errors=True)
    for name in plan.zones:
        gen, desc = PROCEDURAL_ZONES[name]
        z = work / "zones" / name
        gen().write(z, desc)
        t = (z / "zone.toml").read_text()
        t = t.replace("resolution = 512", f"resolution = {plan.resolution}")
        t = t.replace("levels = [1, 3, 6, 10, 16, 25, 40, 70, 120]", f"levels = {plan.levels}")
        t = t.replace("[bake]\n", f"[bake]\ntile_size = {plan.tile}\n")
        if f"resolution = {plan.resolution}" not in t or f"tile_size = {plan.tile}" not in t:
            raise RuntimeError(f"{z / 'zone.toml'}: the example's format changed; cannot shrink it")
        (z / "zone.toml").write_text(t)
        for lt in (z / "lighting").glob("*.toml"):
            if lt.stem not in plan.tods:
                lt.unlink()
        missing = [t for t in plan.tods if not (z / "lighting" / f"{t}.toml").is_file()]
        if missing:
            raise RuntimeError(f"{name}: no lighting for {missing}")
    (work / ".gitattributes").write_text("*.glb binary\n*.exr binary\n*.png binary\n")
    (work / "README.md").write_text("chaos test asset repository\n")
    git(dest, "init", "-q", "--bare", "-b", "main", str(bare))
    git(dest, "init", "-q", "-b", "main", str(work))
    git(work, "add", "-A")
    git(work, "commit", "-q", "-m", "Example zones", env=TEMPLATE_ENV)
    git(work, "push", "-q", str(bare), "main")
    return bare


# --------------------------------------------------------------------------- the store


class Store:
    """The blob store's folder on its own tmpfs (fillable), or a plain folder if mounting is refused."""

    def __init__(self, path: Path, size_mb: int):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.filler = self.path / "chaos-filler"
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(self.path)],
                           capture_output=True, text=True)
        self.mounted = r.returncode == 0
        self.mount_error = "" if self.mounted else (r.stderr.strip() or f"mount exited {r.returncode}")

    @property
    def blobs(self) -> Path:
        return self.path / "blobs"

    def fill(self) -> int:
        """Write zeros until the file system says ENOSPC; returns the bytes written."""
        n = 0
        block = b"\0" * (1 << 20)
        with open(self.filler, "ab", buffering=0) as f:
            while True:
                try:
                    n += f.write(block)
                except OSError as e:
                    if e.errno != errno.ENOSPC:
                        raise
                    break
            for size in (1 << 16, 1 << 12, 1):  # the last crumbs
                while True:
                    try:
                        n += f.write(b"\0" * size)
                    except OSError:
                        break
        return n

    def free(self) -> None:
        self.filler.unlink(missing_ok=True)

    def close(self) -> None:
        self.free()
        if self.mounted:
            subprocess.run(["umount", "-l", str(self.path)], capture_output=True)
            self.mounted = False


# --------------------------------------------------------------------------- the report


@dataclass
class ChaosReport:
    db: str
    plan: ChaosPlan
    wall_s: float = 0.0
    kills: int = 0
    restarts: int = 0
    stops: int = 0
    store_full: int = 0
    store_full_hit: int = 0  # episodes in which a log said the disk was full
    human_pushes: int = 0
    checkin_rejections: int = 0  # the farm's pushes the remote refused (a human pushed first): the race was on
    jobs: int = 0
    attempts: int = 0
    max_job_attempts: int = 0
    over_bound: list[str] = field(default_factory=list)  # jobs with more attempts than max_attempts + faults
    unexplained_extra: int = 0  # extra attempts of jobs that no fault touched
    lost: list[str] = field(default_factory=list)
    duplicated: list[str] = field(default_factory=list)
    hung: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)  # bakes that failed, with their message
    lost_commits: list[str] = field(default_factory=list)
    checked_in: list[str] = field(default_factory=list)
    baked_tree: dict[str, str] = field(default_factory=dict)  # path -> git blob id on the final branch
    events: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def faults(self) -> int:
        return self.kills + self.restarts + self.stops

    @property
    def extra_attempts(self) -> int:
        return self.attempts - self.jobs

    def problems(self) -> list[str]:
        out = []
        for name in ("lost", "duplicated", "hung", "failed", "lost_commits", "over_bound"):
            v = getattr(self, name)
            if v:
                out.append(f"{name}: {v}")
        missing = self.plan.products() - set(self.checked_in)
        if missing:
            out.append(f"not checked in: {sorted(missing)}")
        return out

    def summary(self) -> str:
        return (f"{self.db}: {self.kills} worker kills, {self.restarts} scheduler restarts, {self.stops} stops past "
                f"the lease, {self.store_full} store-full episodes ({self.store_full_hit} hit), "
                f"{self.human_pushes} human pushes ({self.checkin_rejections} check-in pushes refused); "
                f"{self.jobs} jobs, {self.attempts} attempts "
                f"({self.extra_attempts} extra, at most {self.max_job_attempts} for one job); "
                f"lost {len(self.lost)}, duplicated {len(self.duplicated)}, hung {len(self.hung)}, "
                f"failed bakes {len(self.failed)}, lost human commits {len(self.lost_commits)}; {self.wall_s:.1f} s")


# --------------------------------------------------------------------------- the farm


class ChaosFarm:
    """One farm run over a copy of ``template`` in ``root``: ``run()`` -> ChaosReport."""

    def __init__(self, root: Path, db_url: str, template: Path, plan: ChaosPlan, *, log=None):
        self.root = Path(root).absolute()
        self.root.mkdir(parents=True, exist_ok=True)
        self.db_url = db_url
        self.plan = plan
        self.rng = random.Random(plan.seed)
        self.say = log or (lambda text: None)
        self.remote = self.root / "remote.git"
        shutil.copytree(template, self.remote)
        git(self.remote, "config", "core.logAllRefUpdates", "always")
        self.initial = git(self.remote, "rev-parse", "main")
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.store = Store(self.root / "store", plan.store_mb)
        self.server: ServeProcess | None = None
        self.workers: dict[str, subprocess.Popen] = {}  # name -> process (live ones)
        self.worker_logs: list[Path] = []
        self._n_workers = 0
        self.report = ChaosReport(db="postgresql" if db_url.startswith("postgresql") else "sqlite", plan=plan)
        self.pushed: list[str] = []  # human commits that git push reported pushed
        self.touched: dict[int, int] = {}  # job id -> faults that hit it while it was leased
        self._engine = None
        self._humans_stop = threading.Event()
        self._humans_error: list[BaseException] = []
        self._push_lock = threading.Lock()
        self._store_lock = threading.Lock()  # one store-full episode at a time (the assembly one runs in a thread)
        self._push_seq = 0
        if plan.store_fulls and not self.store.mounted:
            self.report.notes.append(f"tmpfs mount refused ({self.store.mount_error}): the store is a plain "
                                     "folder and cannot be filled; store-full episodes skipped")

    # ------------------------------------------------------------------ processes
    def _serve_env(self) -> dict:
        return {"BAKEFARM_VCS_REPO": "file://" + str(self.remote), "BAKEFARM_VCS_BRANCH": "main",
                "BAKEFARM_VCS_POLL_INTERVAL_S": "1", "BAKEFARM_VCS_QUALITY": "preview",
                "BAKEFARM_VCS_SAMPLES": str(self.plan.samples), "BAKEFARM_VCS_AUTHOR_NAME": FARM_NAME,
                "BAKEFARM_VCS_AUTHOR_EMAIL": FARM_EMAIL}

    def start_scheduler(self) -> None:
        p = self.plan
        self.server = ServeProcess(self.root, self.db_url, "--port", str(self.port), "--store", str(self.store.blobs),
                                   "--lease-seconds", str(p.lease_seconds), "--heartbeat-interval", str(p.heartbeat_s),
                                   "--max-attempts", str(p.max_attempts), "--log-level", "INFO",
                                   env=self._serve_env())
        self.server.start(timeout=120)
        if self.server.url.rstrip("/") != self.url:
            raise RuntimeError(f"the scheduler came up on {self.server.url}, not {self.url}")

    def start_worker(self) -> str:
        name = f"w{self._n_workers}"
        self._n_workers += 1
        cache = self.root / "cache" / name
        cache.mkdir(parents=True, exist_ok=True)
        logf = self.root / f"{name}.log"
        self.worker_logs.append(logf)
        env = {**os.environ, "BAKEFARM_WORKER_TOKEN": WORKER_TOKEN}  # the token never in argv
        self.workers[name] = subprocess.Popen(
            [str(worker_exe()), "run", "--server", self.url, "--name", name, "--cache", str(cache), "--threads", "1",
             "--wait", "2", "--backoff-initial", "0.2", "--backoff-max", "1"],
            env=env, stdout=open(logf, "ab"), stderr=subprocess.STDOUT)
        return name

    def close(self) -> None:
        self._humans_stop.set()
        for p in self.workers.values():
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.send_signal(signal.SIGTERM)
        for p in self.workers.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self.server is not None:
            self.server.stop()
        if self._engine is not None:
            self._engine.dispose()
        self.store.close()

    # ------------------------------------------------------------------ looking
    def api(self, path: str):
        """GET /api/v1<path>, or None while the scheduler is down."""
        try:
            r = httpx.get(self.url + "/api/v1" + path, timeout=30)
        except httpx.HTTPError:
            return None
        return r.json() if r.status_code == 200 else None

    def db(self, sql: str, **params) -> list[tuple]:
        """Read the farm's database directly (works while the scheduler is down)."""
        import sqlalchemy as sa

        if self._engine is None:
            self._engine = sa.create_engine(self.db_url, poolclass=sa.pool.NullPool)
        with self._engine.connect() as c:
            return [tuple(r) for r in c.execute(sa.text(sql), params)]

    def leased(self) -> list[tuple[int, str, str, float]]:
        """(job id, lease id, worker id, lease expiry) of every leased job."""
        return self.db("SELECT id, lease_id, worker_id, lease_expiry FROM jobs WHERE state = 'leased'")

    def worker_ids(self) -> dict[str, str]:
        """name -> worker id of the live worker processes."""
        rows = self.db("SELECT id, name FROM workers ORDER BY registered_at")
        return {name: wid for wid, name in rows if name in self.workers}

    def bakes(self) -> list[tuple[str, str, str]]:
        return self.db("SELECT id, state, message FROM bakes")

    def all_bakes_ended(self) -> bool:
        b = self.bakes()
        return len(b) >= len(self.plan.products()) and all(s in TERMINAL for _, s, _ in b)

    def _wait(self, pred, what: str, timeout: float | None = None):
        deadline = time.monotonic() + (timeout or self.plan.deadline_s)
        while True:
            v = pred()
            if v:
                return v
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out waiting for {what}")
            time.sleep(0.05)

    def _log_sizes(self) -> dict[Path, int]:
        files = [self.root / "serve.log", *self.worker_logs]
        return {f: f.stat().st_size if f.exists() else 0 for f in files}

    def _logs_since(self, sizes: dict[Path, int]) -> str:
        out = []
        for f, n in sizes.items():
            if f.exists():
                with open(f, "rb") as h:
                    h.seek(n)
                    out.append(h.read().decode("utf-8", "replace"))
        return "\n".join(out)

    def _note(self, text: str) -> None:
        self.report.events.append(f"{time.monotonic() - self._t0:7.2f} s  {text}")
        self.say(f"   {text}")

    def _hit(self, rows) -> None:
        for job_id, *_ in rows:
            self.touched[job_id] = self.touched.get(job_id, 0) + 1

    # ------------------------------------------------------------------ a victim holding a lease
    def _victim_with_lease(self):
        """(name, worker id, its leased rows) of a live worker that holds a lease, chosen by the RNG."""
        def holders():
            ids = self.worker_ids()
            rows = self.leased()
            by = {n: [r for r in rows if r[2] == wid] for n, wid in ids.items()}
            by = {n: rs for n, rs in by.items() if rs and self.workers[n].poll() is None}
            return by or None

        by = self._wait(lambda: holders() if not self.all_bakes_ended() else {"": []}, "a worker holding a lease")
        if "" in by:
            return None
        name = self.rng.choice(sorted(by))
        return name, self.worker_ids()[name], by[name]

    # ------------------------------------------------------------------ faults
    def kill_worker(self) -> None:
        v = self._victim_with_lease()
        if v is None:
            self._note("kill: skipped, every bake had ended")
            return
        name, wid, rows = v
        p = self.workers.pop(name)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        self._hit(rows)
        self.report.kills += 1
        new = self.start_worker()
        self._note(f"SIGKILL {name} holding job {rows[0][0]}; started {new}")

    def stop_worker(self) -> None:
        v = self._victim_with_lease()
        if v is None:
            self._note("stop: skipped, every bake had ended")
            return
        name, wid, rows = v
        p = self.workers[name]
        p.send_signal(signal.SIGSTOP)
        lease_ids = [r[1] for r in rows]
        self._hit(rows)
        self.report.stops += 1
        self._note(f"SIGSTOP {name} holding job {rows[0][0]}")

        def expired():
            got = self.db("SELECT lease_id, outcome FROM attempts WHERE worker_id = :w", w=wid)
            ended = {lease: outcome for lease, outcome in got if lease in lease_ids}
            return all(ended.get(lease) is not None for lease in lease_ids)

        try:
            self._wait(expired, f"the lease of stopped worker {name} to expire")
        finally:
            p.send_signal(signal.SIGCONT)
        self._note(f"SIGCONT {name}: its lease had ended in the database")

    def restart_scheduler(self) -> None:
        # any leased job: its tile (well under a second at these sizes) finishes during the outage
        # a lease seen by one query can end before the kill lands (the tile finished): the
        # database is frozen once the scheduler is dead, so look again then and retry if empty
        for _ in range(50):
            self._wait(lambda: self.leased() or self.all_bakes_ended(), "a leased job")
            if not self.leased() and self.all_bakes_ended():
                self._note("restart: skipped, every bake had ended")
                return
            self.server.kill()
            self.server.log.close()
            rows = self.leased()
            if rows:
                break
            self._note("SIGKILL scheduler just after its last lease ended: restarted at once, trying again")
            self.start_scheduler()
        else:
            raise RuntimeError("restart: 50 tries, and every time the lease ended before the kill")
        self._hit(rows)
        self.report.restarts += 1
        latest = max((r[3] for r in rows if r[3] is not None), default=time.time())
        self._note(f"SIGKILL scheduler with {len(rows)} jobs leased")
        # down until every lease it recorded is past its expiry: the outage outlasts a lease
        self._wait(lambda: time.time() > latest, "the recorded leases to pass their expiry",
                   timeout=self.plan.lease_seconds + 60)
        self.start_scheduler()
        self._note("scheduler restarted (same port, same database)")

    def store_full_episode(self, moment: str = "upload") -> None:
        """Fill the store while jobs are leased (``upload``) or while a bake assembles
        (``assembly``), until a log line says a write hit the full disk; then free it."""
        with self._store_lock:
            self._store_full_episode(moment)

    def _store_full_episode(self, moment: str) -> None:
        if not self.store.mounted:
            return
        if moment == "upload":
            self._wait(lambda: self.leased() or self.all_bakes_ended(), "a leased job")
        else:
            self._wait(lambda: any(s == "assembling" for _, s, _ in self.bakes()) or self.all_bakes_ended(),
                       "a bake assembling")
        if self.all_bakes_ended():
            self._note(f"store full ({moment}): skipped, every bake had ended")
            return
        sizes = self._log_sizes()
        n = self.store.fill()
        self.report.store_full += 1
        self._note(f"store filled during {moment} ({n >> 20} MiB of filler)")

        def said_full() -> bool:  # a log line about the full disk (from the assembler, for that moment)
            lines = self._logs_since(sizes).splitlines()
            return any(any(w in line for w in DISK_FULL_WORDS) and (moment == "upload" or "assembl" in line.lower())
                       for line in lines)

        try:
            self._wait(lambda: said_full() or self.all_bakes_ended(), "a write to hit the full store", timeout=120)
            if said_full():
                self.report.store_full_hit += 1
                self._note("a log said the store is full")
            else:
                self._note("store full: every bake ended before a write hit it")
        except TimeoutError:
            self.report.notes.append(f"a store-full episode ({moment}) ended after 120 s without a log line about it")
        finally:
            self.store.free()
        self._note("store freed")

    # ------------------------------------------------------------------ humans
    def _humans(self) -> None:
        try:
            clones = []
            for name in ("ada", "bo"):
                d = self.root / "humans" / name
                git(self.root, "clone", "-q", str(self.remote), str(d))
                env = {"GIT_AUTHOR_NAME": name, "GIT_AUTHOR_EMAIL": f"{name}@example.com",
                       "GIT_COMMITTER_NAME": name, "GIT_COMMITTER_EMAIL": f"{name}@example.com"}
                clones.append((name, d, env))
            seen_ended = 0
            while not self._humans_stop.is_set():
                rows = self.bakes()
                ended = sum(1 for _, s, _ in rows if s in TERMINAL)
                if ended > seen_ended and len(self.pushed) < self.plan.pushes_while_baking:
                    seen_ended = ended
                    self._push(*self.rng.choice(clones))
                    continue
                # the last bake assembling: its end starts the check-in, so the race starts now
                if len(rows) >= len(self.plan.products()) and ended >= len(rows) - 1 \
                        and all(s in TERMINAL or s == "assembling" for _, s, _ in rows):
                    break
                time.sleep(0.05)
            if self.plan.push_burst:
                self._race_the_checkin(clones)
        except BaseException as e:  # reported by run()
            self._humans_error.append(e)

    def _race_the_checkin(self, clones) -> None:
        """Every human pushes in a tight loop, each from its own thread, from the moment the last
        bake began assembling until the farm's check-in is recorded (then once more), at most
        push_burst in all."""
        budget = [self.plan.push_burst]
        lock = threading.Lock()

        def human(clone):
            after = 1
            while not self._humans_stop.is_set():
                with lock:
                    if budget[0] <= 0:
                        return
                    budget[0] -= 1
                self._push(*clone)
                if self._checked_in() is not None:
                    after -= 1
                    if after < 0:
                        return

        threads = [threading.Thread(target=human, args=(c,), daemon=True) for c in clones]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    def _push(self, name: str, clone: Path, env: dict) -> None:
        with self._push_lock:
            n = self._push_seq
            self._push_seq += 1
        notes = clone / "notes"
        notes.mkdir(exist_ok=True)
        (notes / f"{name}-{n}.md").write_text(f"{name}'s note {n}\n")
        git(clone, "add", "notes")
        git(clone, "commit", "-q", "-m", f"notes: {name} {n}", env=env)
        for _ in range(100):
            r = subprocess.run(["git", "push", "-q", "origin", "main"], cwd=clone, capture_output=True, text=True,
                               env={**os.environ, **env}, timeout=120)
            if r.returncode == 0:
                sha = git(clone, "rev-parse", "HEAD")
                self.pushed.append(sha)
                self.report.human_pushes += 1
                self._note(f"{name} pushed {sha[:10]}")
                return
            git(clone, "pull", "-q", "--rebase", "origin", "main", env=env)
        raise RuntimeError(f"{name} could not push after 100 tries")

    # ------------------------------------------------------------------ the run
    def _checked_in(self):
        s = self.api("/vcs/status")
        if s is None or s.get("products") or s.get("groups"):
            return None
        recs = [r for r in s.get("checkins", []) if r.get("source_commit") == self.initial]
        if recs or (s.get("failures") and self.all_bakes_ended()):
            return s
        return None

    def run(self) -> ChaosReport:
        p = self.plan
        if not worker_exe().exists():
            raise RuntimeError(f"the C++ worker is not built: {worker_exe()} (make build)")
        self._t0 = time.monotonic()
        self.start_scheduler()
        for _ in range(p.workers):
            self.start_worker()
        humans = None
        try:
            self._wait(lambda: len(self.bakes()) >= len(p.products()), "the watcher to submit every product",
                       timeout=p.deadline_s)
            self._note(f"{len(self.bakes())} bakes submitted by the watcher")
            if p.pushes_while_baking or p.push_burst:
                humans = threading.Thread(target=self._humans, name="humans", daemon=True)
                humans.start()
            # faults while jobs run, in a seeded order; a store-full episode while a bake assembles last
            # (bakes assemble at the end); with one episode it is the assembly one only if asked
            n_upload = (p.store_fulls + 1) // 2
            script = (["kill"] * p.worker_kills + ["restart"] * p.scheduler_restarts + ["stop"] * p.worker_stops
                      + ["store"] * n_upload)
            self.rng.shuffle(script)
            # stops last: while one worker is stopped the others use up the queue, and a fault
            # after that might find no lease to wait for (kills and outages use up nothing)
            script.sort(key=lambda f: f == "stop")
            uploads_done = threading.Event()
            upload_episodes = [0]

            def store_upload() -> None:
                try:
                    self.store_full_episode()
                finally:
                    upload_episodes[0] += 1
                    if upload_episodes[0] >= n_upload:
                        uploads_done.set()

            if n_upload == 0:
                uploads_done.set()
            do = {"kill": self.kill_worker, "restart": self.restart_scheduler, "stop": self.stop_worker,
                  "store": store_upload}
            # the assembly episode (after the upload ones) waits for a bake assembling beside the
            # other faults: an assembly streamed while its bake ran is over within a fraction of a
            # second of the last tile, so waiting after the last fault could find every bake ended
            asm_errors: list[BaseException] = []

            def store_assembly() -> None:
                try:
                    uploads_done.wait(timeout=p.deadline_s)
                    for _ in range(p.store_fulls - n_upload):
                        self.store_full_episode("assembly")
                except BaseException as e:  # re-raised below
                    asm_errors.append(e)

            asm = threading.Thread(target=store_assembly, name="store-assembly", daemon=True)
            asm.start()
            for fault in script:
                do[fault]()
            asm.join(timeout=max(p.deadline_s - (time.monotonic() - self._t0), 1.0))
            if asm_errors:
                raise asm_errors[0]
            left = p.deadline_s - (time.monotonic() - self._t0)
            try:
                self._wait(lambda: self.all_bakes_ended() and self._checked_in(), "every bake to end and check in",
                           timeout=max(left, 1.0))
            except TimeoutError:
                self.report.hung = [f"{b}: {s} {m}".strip() for b, s, m in self.bakes() if s not in TERMINAL]
                if not self.report.hung:
                    self.report.hung = ["the watcher never checked in (bakes ended): "
                                        + json.dumps(self.api("/vcs/status") or {})[:2000]]
            if humans is not None:
                humans.join(timeout=120)
                if humans.is_alive():
                    self.report.hung.append("the human pushes never finished")
            self.report.wall_s = time.monotonic() - self._t0
            if self._humans_error:
                raise self._humans_error[0]
            self._collect()
        finally:
            self.close()
        return self.report

    def _collect(self) -> None:
        r, p = self.report, self.plan
        jobs = self.db("SELECT id, bake_id, name, state FROM jobs")
        counts = {jid: (n, done) for jid, n, done in self.db(
            "SELECT job_id, COUNT(*), SUM(CASE WHEN outcome = 'done' THEN 1 ELSE 0 END) FROM attempts GROUP BY job_id")}
        bakes = {b: (s, m) for b, s, m in self.bakes()}
        r.jobs = len(jobs)
        r.attempts = sum(n for n, _ in counts.values())
        r.max_job_attempts = max((n for n, _ in counts.values()), default=0)
        bound = p.max_attempts + r.faults
        for jid, bake, name, state in jobs:
            n, done = counts.get(jid, (0, 0))
            if n > bound:
                r.over_bound.append(f"{name}: {n} attempts > {p.max_attempts} + {r.faults}")
            if n > 1 + self.touched.get(jid, 0):
                r.unexplained_extra += n - 1 - self.touched.get(jid, 0)
            if (done or 0) > 1:
                r.duplicated.append(f"{name}: {done} results recorded")
            if bakes[bake][0] == "done" and (state != "done" or not done):
                r.lost.append(f"{name}: {state}, {done} results, in a done bake")
        r.failed = [f"{b}: {m}" for b, (s, m) in bakes.items() if s == "failed"]
        serve_log = (self.root / "serve.log").read_text(encoding="utf-8", errors="replace")
        r.checkin_rejections = serve_log.count('"vcs_push_rejected"')
        head = git(self.remote, "rev-parse", "main")
        for c in self.pushed:
            if subprocess.run(["git", "merge-base", "--is-ancestor", c, head], cwd=self.remote).returncode != 0:
                r.lost_commits.append(c)
        for line in git(self.remote, "ls-tree", "-r", head, "baked").splitlines():
            meta, path = line.split("\t", 1)
            r.baked_tree[path] = meta.split()[2]
        for c in git(self.remote, "rev-list", head).split():
            if git(self.remote, "log", "-1", "--format=%ae", c) == FARM_EMAIL:
                msg = git(self.remote, "log", "-1", "--format=%B", c)
                r.checked_in += [line.split()[-1] for line in msg.splitlines()
                                 if line.startswith("Bakefarm-Inputs-Hash:")]


def reference_bake(zone_dir: Path, tod: str, out: Path, samples: int, products: str) -> Path:
    """``bakefarm bake`` of the same zone with the watcher's quality and samples."""
    subprocess.run([BAKEFARM, "bake", str(zone_dir), "--tod", tod, "--out", str(out), "--quality", "preview",
                    "--samples", str(samples), "--products", products, "--threads", "2", "--no-progress",
                    "--worker", str(worker_exe())], check=True, capture_output=True, timeout=600)
    return out


def compare_trees(got: dict[str, str], want: dict[str, str]) -> list[str]:
    """Paths whose git blob ids differ (or exist on one side only)."""
    return sorted(p for p in set(got) | set(want) if got.get(p) != want.get(p))
