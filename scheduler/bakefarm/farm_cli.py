"""Farm commands of the ``bakefarm`` CLI (registered in cli.COMMAND_MODULES).  ``bakefarm
serve`` belongs to the service package (``bakefarm_service.cli``, a ``bakefarm.commands`` entry
point): the core never imports the service.

    bakefarm worker  --count N [--server URL] [--token-file PATH] [--worker PATH] [-- EXTRA ARGS]
    bakefarm submit  ZONE_DIR [--tod NAME] [--products LIST] [--quality Q] [--samples N]
                     [--source artist|commit] [--ref TEXT] [--priority W] [--wait] [--out DIR]
    bakefarm status  [--json] [--once] [--bake ID]
    bakefarm cancel  BAKE_ID

Server and tokens come from flags or the environment: ``BAKEFARM_SERVER`` (default
http://127.0.0.1:8600), ``BAKEFARM_WORKER_TOKEN``, ``BAKEFARM_SUBMIT_TOKEN``; ``submit`` and
``cancel`` take an artist's own token from ``BAKEFARM_ARTIST_TOKEN`` first.

Errors are raised as :mod:`bakefarm.cli_errors` exceptions (HTTP errors as ``ApiError``, an
unreachable server as httpx's own errors) and become one line in ``cli.main``.  A bake id may
be any unique prefix of it (``status`` shows the first 8 characters, ``--json`` the full id).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

DEFAULT_SERVER = "http://127.0.0.1:8600"
TERMINAL = ("done", "failed", "cancelled")


def _server(args) -> str:
    return (getattr(args, "server", None) or os.environ.get("BAKEFARM_SERVER") or DEFAULT_SERVER).rstrip("/")


def token_and_source(args, envs: tuple[str, ...]) -> tuple[str, str] | None:
    """(--token or the first of ``envs`` that is set, which of them), or None when none is."""
    if getattr(args, "token", None):
        return args.token, "--token"
    for env in envs:
        if os.environ.get(env):
            return os.environ[env], env
    return None


def _token(args, env: str) -> str:
    from .cli_errors import UsageError

    t = getattr(args, "token", None) or os.environ.get(env)
    if not t:
        raise UsageError(f"no token: pass --token or set {env}")
    return t


def register(sub) -> None:
    from .cli import _positive_int, _products

    w = sub.add_parser("worker", help="start N local C++ workers (bakefarm-worker run)")
    w.add_argument("--count", type=_positive_int, default=1, metavar="N")
    w.add_argument("--server", metavar="URL")
    w.add_argument("--token-file", metavar="PATH", type=Path,
                   help="file holding the farm's worker token (else $BAKEFARM_WORKER_TOKEN)")
    w.add_argument("--token", metavar="T",
                   help="the token itself: visible to every user in the process list; prefer the above")
    w.add_argument("--worker", metavar="PATH", help="bakefarm-worker binary")
    w.add_argument("--nice", type=_nice, default=10, metavar="N",
                   help="run the workers N steps nicer (default 10; 0: this process's priority): a worker "
                        "on a desktop or beside the scheduler yields the cores to them")
    w.add_argument("extra", nargs=argparse.REMAINDER, help="after --: more arguments for bakefarm-worker run")
    w.set_defaults(run=cmd_worker)

    b = sub.add_parser("submit", help="queue a bake of a zone through the farm")
    b.add_argument("zone_dir", metavar="ZONE_DIR", type=Path)
    b.add_argument("--tod", metavar="NAME", help="time of day (needed for irradiance)")
    b.add_argument("--products", type=_products, default=None, metavar="LIST",
                   help="comma-separated (default: irradiance,ao,height; ao,height without --tod)")
    b.add_argument("--quality", choices=("preview", "final"), default="preview")
    b.add_argument("--samples", type=_positive_int, metavar="N")
    b.add_argument("--source", choices=("artist", "commit"), default="artist")
    b.add_argument("--ref", default="", help="commit id or submitter name")
    b.add_argument("--priority", type=_positive_int, metavar="W", help="fair-share weight")
    b.add_argument("--force", action="store_true", help="bake again even if identical inputs were baked")
    b.add_argument("--wait", action="store_true", help="wait until the bakes end")
    b.add_argument("--out", type=Path, metavar="DIR", help="download the results here (implies --wait)")
    b.add_argument("--server", metavar="URL")
    b.add_argument("--token", metavar="T", help="an artist token ($BAKEFARM_ARTIST_TOKEN) or the submit token "
                                                "($BAKEFARM_SUBMIT_TOKEN)")
    b.add_argument("--json", action="store_true", help="print the bakes as JSON")
    b.set_defaults(run=cmd_submit)

    t = sub.add_parser("status", help="the farm's bakes and workers (live table)")
    t.add_argument("--server", metavar="URL")
    t.add_argument("--json", action="store_true", help="one JSON document, for scripts")
    t.add_argument("--once", action="store_true", help="print the table once (default when not a terminal)")
    t.add_argument("--bake", metavar="ID", help="one bake, with its jobs (any unique prefix of its id)")
    t.add_argument("--interval", type=float, default=1.0)
    t.add_argument("--follow", action="store_true",
                   help="print the farm's transitions as they happen, one line each (the event stream; with --json "
                        "one JSON object a line; needs --token or $BAKEFARM_VIEWER_TOKEN, $BAKEFARM_SUBMIT_TOKEN or "
                        "$BAKEFARM_ARTIST_TOKEN)")
    t.add_argument("--token", metavar="T", help="--follow: a read credential (the viewer token is enough)")
    t.add_argument("--count", type=int, metavar="N", help="--follow: stop after N events")
    t.set_defaults(run=cmd_status)

    c = sub.add_parser("cancel", help="cancel a bake and its jobs")
    c.add_argument("bake_id", metavar="BAKE_ID", help="the bake's id, or any unique prefix of it")
    c.add_argument("--server", metavar="URL")
    c.add_argument("--token", metavar="T",
                   help="an artist token ($BAKEFARM_ARTIST_TOKEN: only your own bakes) or the submit token "
                        "($BAKEFARM_SUBMIT_TOKEN)")
    c.set_defaults(run=cmd_cancel)


# --------------------------------------------------------------------------- worker


def _worker_has_run(exe: Path) -> bool:
    try:
        r = subprocess.run([str(exe), "run", "--help"], capture_output=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def check_worker_token(args) -> None:
    """Before starting workers: the scheduler answers and knows the worker token, so that a wrong
    --server or token is one line here instead of N daemons retrying or exiting in JSON logs.
    (``bakefarm-worker run`` started directly still retries an unreachable server.)  The probe is a
    registration that cannot succeed (threads=0): the token is checked (401/403) and the body
    refused (422), so no worker is created."""
    with _client(args, "BAKEFARM_WORKER_TOKEN") as client:
        r = client.post("/workers/register", json={"threads": 0})
        if r.status_code != 422:
            _check(r, "worker", token_env="BAKEFARM_WORKER_TOKEN")


def _worker_token(args) -> str:
    from .cli import UsageError

    if args.token_file is not None:
        try:
            token = args.token_file.read_text().splitlines()[0].strip() if args.token_file.stat().st_size else ""
        except OSError as e:
            raise UsageError(f"--token-file {args.token_file}: cannot read: {e.strerror}") from None
        if not token:
            raise UsageError(f"--token-file {args.token_file}: the first line holds no token")
        if args.token_file.stat().st_mode & 0o077:
            print(f"warning: {args.token_file} is readable by other users; chmod 600 it", file=sys.stderr)
        return token
    if args.token:
        print("warning: --token puts the worker token in the process list, where every user of this machine "
              "can read it; use BAKEFARM_WORKER_TOKEN or --token-file", file=sys.stderr)
    return _token(args, "BAKEFARM_WORKER_TOKEN")


def _nice(text: str) -> int:
    from .cli import UsageError

    try:
        n = int(text)
    except ValueError:
        n = -1
    if not 0 <= n <= 19:
        raise UsageError(f"--nice {text}: expected 0 to 19 (how many steps nicer than this process)")
    return n


def cmd_worker(args) -> int:
    from .bake import find_worker
    from .cli import UsageError

    exe = find_worker(args.worker)
    if not _worker_has_run(exe):
        raise UsageError(f"{exe} has no 'run' command (the worker daemon): rebuild it")
    token = _worker_token(args)
    args.token = token  # the probe below authenticates with it too (it is not put in any argv)
    check_worker_token(args)
    extra = [a for a in (args.extra or []) if a != "--"]
    # The token goes to the children in their environment (readable only by this user), never
    # in argv: /proc/PID/cmdline is world-readable.
    cmd = [str(exe), "run", "--server", _server(args)] + extra
    env = {**os.environ, "BAKEFARM_WORKER_TOKEN": token}
    # nicer, not slower: with idle cores a nice worker bakes as fast; beside the scheduler (a
    # bake's assembly, the API) or an artist's tools it takes only what they leave
    nicer = (lambda: os.nice(args.nice)) if args.nice else None
    procs = [subprocess.Popen(cmd, env=env, preexec_fn=nicer) for _ in range(args.count)]
    print(f"started {args.count} worker{'s' if args.count > 1 else ''}: "
          f"{' '.join(str(p.pid) for p in procs)} -> {_server(args)}", file=sys.stderr, flush=True)

    def forward(signum, _frame):
        for p in procs:
            if p.poll() is None:
                p.send_signal(signum)

    old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        codes = [p.wait() for p in procs]
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return max((c for c in codes if c > 0), default=0)


# --------------------------------------------------------------------------- client helpers


def _client(args, token_env: str | None):
    import httpx

    headers = {}
    if token_env is not None:
        headers["Authorization"] = f"Bearer {_token(args, token_env)}"

    def refused(r):  # a refused credential, whichever call met it, names where the token comes from
        if r.status_code in (401, 403):
            r.read()
            _check(r, getattr(args, "command", None) or "request", token_env=token_env)

    return httpx.Client(base_url=_server(args) + "/api/v1", headers=headers, timeout=60.0,
                        event_hooks={"response": [refused]})


def _check(r, what: str, *, token_env: str | None = None):
    from .cli_errors import ApiError, problem_detail

    if r.status_code >= 400:
        detail, field = problem_detail(r)
        url = r.request.url
        raise ApiError(what, r.status_code, detail, f"{url.scheme}://{url.netloc.decode()}",
                       field=field if r.status_code == 422 else None, token_env=token_env,
                       scheduler="json" in r.headers.get("content-type", ""))
    return r


BAKE_ID_LENGTH = 32
PREFIX_SCAN = 1000  # the most recent bakes a prefix is looked up among (the API's list limit)


def resolve_bake_id(client, text: str) -> str:
    """The full id of the bake whose id starts with ``text`` (``status`` shows 8 characters).
    A full id is taken as it is (a 404 then says the scheduler does not know it)."""
    from .cli_errors import CliError, UsageError

    prefix = text.strip().lower()
    if not prefix or len(prefix) > BAKE_ID_LENGTH or any(c not in "0123456789abcdef" for c in prefix):
        raise UsageError(f"{text!r} is not a bake id: give the id, or its first characters, as "
                         "`bakefarm status` shows it")
    if len(prefix) == BAKE_ID_LENGTH:
        return prefix
    rows = _check(client.get("/bakes", params={"limit": PREFIX_SCAN}), "bake id").json()
    found = [b for b in rows if b["bake_id"].startswith(prefix)]
    if len(found) == 1:
        return found[0]["bake_id"]
    if not found:
        among = f"among the {len(rows)} most recent bakes" if len(rows) >= PREFIX_SCAN else "on the scheduler"
        raise CliError(f"no bake id starts with {prefix} {among}: `bakefarm status` lists them "
                       "(`--json` with full ids)")
    shown = ", ".join(f"{b['bake_id']} ({b['zone']} {b['tod'] or 'geom'} {b['product']})" for b in found[:6])
    more = f" and {len(found) - 6} more" if len(found) > 6 else ""
    raise CliError(f"bake id prefix {prefix} is ambiguous: {shown}{more}: give more characters")


def zone_files(zone, lighting) -> list[dict]:
    """(path relative to the zone folder, sha256, absolute path) of every input file."""
    from .zones import sha256_file

    files = list(zone.input_files()) + (list(lighting.input_files()) if lighting is not None else [])
    out, seen = [], set()
    root = zone.root.resolve()
    for f in files:
        rel = Path(f).resolve().relative_to(root).as_posix()
        if rel in seen:
            continue
        seen.add(rel)
        out.append({"path": rel, "sha256": sha256_file(f), "file": Path(f)})
    return out


@dataclass(frozen=True)
class Uploaded:
    """What :func:`upload_missing` did: blobs sent and their bytes, blobs the farm already had."""

    files: int
    bytes: int
    already: int


def upload_missing(client, files: list[dict]) -> Uploaded:
    """Upload the blobs the server lacks (``POST /blobs/missing``, then a ``PUT`` each), once per content."""
    wanted = sorted({f["sha256"] for f in files})
    r = _check(client.post("/blobs/missing", json={"sha256": wanted}), "blobs")
    missing = set(r.json()["missing"])
    already = len(set(wanted) - missing)
    sent = size = 0
    for f in files:
        if f["sha256"] in missing:
            data = f["file"].read_bytes()
            _check(client.put(f"/blobs/{f['sha256']}", content=data,
                              headers={"Content-Type": "application/octet-stream"}), f"upload {f['path']}")
            missing.discard(f["sha256"])
            sent += 1
            size += len(data)
    return Uploaded(sent, size, already)


def upload_inputs(client, files: list[dict]) -> int:
    """Upload the blobs the server lacks; returns how many were sent."""
    return upload_missing(client, files).files


def bake_request(zone: str, tod: str | None, product: str, files: list[dict], *, quality="preview", samples=None,
                 source="artist", ref="", priority=None, force=False, **extra) -> dict:
    """The body of ``POST /bakes`` for one product (``extra``: more fields, e.g. region, base_commit)."""
    return {"zone": zone, "tod": tod if product == "irradiance" else None, "product": product,
            "quality": quality, "samples": samples, "source": source, "source_ref": ref,
            "priority": priority, "force": force,
            "files": [{"path": f["path"], "sha256": f["sha256"]} for f in files], **extra}


def submit(client, zone_dir: Path, tod: str | None, products, *, quality="preview", samples=None,
           source="artist", ref="", priority=None, force=False) -> list[dict]:
    """Validate locally, upload the inputs, queue one bake per product; returns the bakes."""
    from .zones import load_lighting, load_zone

    zone = load_zone(zone_dir)
    lighting = load_lighting(zone, tod) if tod else None
    if products is None:
        products = ("irradiance", "ao", "height") if tod else ("ao", "height")
    if "irradiance" in products and lighting is None:
        from .cli import UsageError

        raise UsageError("submit: --tod NAME is required for the irradiance product")
    files = zone_files(zone, lighting)
    upload_inputs(client, files)
    bakes = []
    for product in products:
        use = files if product == "irradiance" else zone_files(zone, None)
        body = bake_request(zone.name, tod, product, use, quality=quality, samples=samples, source=source,
                            ref=ref, priority=priority, force=force)
        bakes.append(_check(client.post("/bakes", json=body), f"submit {product}").json())
    return bakes


def wait_for(client, bake_ids: list[str], *, progress: bool = False, timeout: float | None = None,
             interval: float = 0.5) -> list[dict]:
    deadline = None if timeout is None else time.monotonic() + timeout
    bar = None
    if progress:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>5.1f}%"),
                       TimeElapsedColumn(), console=Console(stderr=True))
        bar.start()
        tasks = {b: bar.add_task(b[:8], total=1.0) for b in bake_ids}
    try:
        while True:
            rows = [_check(client.get(f"/bakes/{b}"), "status").json() for b in bake_ids]
            if bar is not None:
                for r in rows:
                    bar.update(tasks[r["bake_id"]], completed=r["progress"]["fraction"],
                               description=f"{r['zone']} {r['tod'] or 'geom'} {r['product']} [{r['state']}]")
            if all(r["state"] in TERMINAL for r in rows):
                return rows
            if deadline is not None and time.monotonic() > deadline:
                raise RuntimeError("timed out waiting for the bakes: "
                                   + ", ".join(f"{r['bake_id'][:8]} {r['state']}" for r in rows))
            time.sleep(interval)
    finally:
        if bar is not None:
            bar.stop()


def download_outputs(client, bake: dict, dest: Path, *, only: Mapping[str, str] | None = None) -> list[Path]:
    """The bake's outputs under ``dest``, each written to a temporary file beside it and renamed
    into place.  ``only``: {output path: file name under dest} of the outputs to fetch (others
    are skipped)."""
    out = []
    for o in bake.get("outputs", []):
        if only is not None and o["path"] not in only:
            continue
        p = dest / (only[o["path"]] if only is not None else o["path"])
        p.parent.mkdir(parents=True, exist_ok=True)
        r = _check(client.get(f"/blobs/{o['sha256']}"), f"download {o['path']}")
        tmp = p.with_name(p.name + ".part")
        tmp.write_bytes(r.content)
        tmp.replace(p)
        out.append(p)
    return out


def cmd_submit(args) -> int:
    with _client(args, submitter_token_env(args)) as client:
        bakes = submit(client, args.zone_dir, args.tod, args.products, quality=args.quality,
                       samples=args.samples, source=args.source, ref=args.ref, priority=args.priority,
                       force=args.force)
        for b in bakes:
            note = " (identical inputs: reusing it)" if b.get("deduplicated") else ""
            print(f"bake {b['bake_id']} {b['zone']} {b['tod'] or 'geom'} {b['product']}: {b['state']}, "
                  f"{b['jobs']} jobs{note}", file=sys.stderr if args.json else sys.stdout)
        if not (args.wait or args.out):
            if args.json:
                print(json.dumps(bakes, indent=2))
            return 0
        rows = wait_for(client, [b["bake_id"] for b in bakes], progress=sys.stderr.isatty())
        ok = all(r["state"] == "done" for r in rows)
        for r in rows:
            line = f"bake {r['bake_id']} {r['product']}: {r['state']}"
            if r["state"] == "done" and r.get("result_dir"):
                line += f" -> {r['result_dir']}"
            elif r["message"]:
                line += f": {r['message']}"
            print(line, file=sys.stderr if args.json else sys.stdout)
        if args.out and ok:
            for r in rows:
                files = download_outputs(client, r, args.out / r["product"])
                print(f"{len(files)} files -> {args.out / r['product']}", file=sys.stderr if args.json else sys.stdout)
        if args.json:
            print(json.dumps(rows, indent=2))
        return 0 if ok else 1


def submitter_token_env(args) -> str:
    """Where ``submit`` and ``cancel`` take their token from: ``--token``, else
    ``$BAKEFARM_ARTIST_TOKEN`` (a named artist's, from ``bakefarm artist add``), else
    ``$BAKEFARM_SUBMIT_TOKEN`` (the farm's shared one).  Returns the variable to name in errors."""
    if not getattr(args, "token", None) and os.environ.get("BAKEFARM_ARTIST_TOKEN"):
        return "BAKEFARM_ARTIST_TOKEN"
    return "BAKEFARM_SUBMIT_TOKEN"


def cmd_cancel(args) -> int:
    from .cli_errors import ApiError, CliError

    env = submitter_token_env(args)
    token = _token(args, env)
    # the token is set here, not by _client: a 403 is then the scheduler's own reason (an artist
    # token and another artist's bake), not a wrong token; a 401 still says where the token came from
    with _client(args, None) as client:
        client.headers["Authorization"] = f"Bearer {token}"
        try:
            bake_id = resolve_bake_id(client, args.bake_id)
            r = _check(client.post(f"/bakes/{bake_id}/cancel"), "cancel").json()
        except ApiError as e:
            if e.status != 401:
                raise
            where = "--token" if getattr(args, "token", None) else env
            fix = ("ask the farm's admin for a new one (`bakefarm artist add NAME` on the scheduler host)"
                   if where == "BAKEFARM_ARTIST_TOKEN" else
                   "pass --token or set BAKEFARM_ARTIST_TOKEN (an artist's) or BAKEFARM_SUBMIT_TOKEN (the one "
                   "`bakefarm serve` was given with --submit-token)")
            raise CliError(f"cancel: the scheduler at {e.server} refused the token from {where} "
                           f"(HTTP 401: {e.detail}): {fix}") from None
        print(f"bake {r['bake_id']}: {r['state']}")
    return 0


# --------------------------------------------------------------------------- status


def _snapshot(client, bake: str | None) -> dict:
    if bake:
        return {"bake": _check(client.get(f"/bakes/{bake}"), "status").json()}
    return {"bakes": _check(client.get("/bakes"), "status").json(),
            "workers": _check(client.get("/workers"), "status").json()}


def _table(snap: dict):
    from rich.console import Group
    from rich.progress_bar import ProgressBar
    from rich.table import Table

    if "bake" in snap:
        b = snap["bake"]
        t = Table(title=f"bake {b['bake_id']} {b['zone']} {b['tod'] or 'geom'} {b['product']}: {b['state']}")
        for c in ("job", "state", "progress", "worker", "leases", "failures", "seconds"):
            t.add_column(c)
        for j in b["jobs_detail"]:
            frac = 1.0 if j["state"] == "done" else (j["done"] / j["total"] if j["total"] else 0.0)
            t.add_row(j["job_id"], j["state"], ProgressBar(total=1.0, completed=frac, width=20),
                      (j["worker_id"] or "")[:8], str(j["leases"]), str(j["failures"]),
                      f"{j['seconds']:.2f}" if j["seconds"] is not None else "")
        return t
    t = Table(title="bakes")
    for c in ("bake", "zone", "tod", "product", "source", "by", "prio", "state", "progress", "", "jobs", "leased"):
        t.add_column(c)
    for b in snap["bakes"]:
        p = b["progress"]
        # by: the artist whose token submitted it; "-" for commits and the shared submit token
        t.add_row(b["bake_id"][:8], b["zone"], b["tod"] or "-", b["product"], b["source"],
                  b.get("submitted_by") or "-", str(b["priority"]), b["state"],
                  ProgressBar(total=1.0, completed=p["fraction"], width=24), f"{100 * p['fraction']:.0f}%",
                  f"{p['done']}/{b['jobs']}", str(p["leased"]))
    failed = [b for b in snap["bakes"] if b["state"] == "failed" and b.get("message")][:5]
    if failed:  # why (bad input in the asset repo, a job that no worker could finish, ...)
        t.caption = "\n".join(f"failed {b['bake_id'][:8]} {b['zone']}/{b['tod'] or 'geom'}/{b['product']}: "
                               f"{b['message'][:300]}" for b in failed)
        t.caption_justify = "left"
    w = Table(title="workers")
    for c in ("worker", "name", "host", "threads", "online", "job"):
        w.add_column(c)
    for x in snap["workers"]:
        if x["signed_off"]:
            continue
        w.add_row(x["worker_id"][:8], x["name"], x["hostname"], str(x["threads"]), "yes" if x["online"] else "no",
                  x["job_id"] or "")
    return Group(t, w)


def cmd_status(args) -> int:
    from rich.console import Console
    from rich.live import Live

    with _client(args, None) as client:
        if args.bake:
            args.bake = resolve_bake_id(client, args.bake)
        if args.follow:  # the event stream (status_follow.py)
            from .status_follow import follow, stream_token

            token, where = stream_token(args)
            return follow(_server(args), token, where, bake=args.bake, as_json=args.json, count=args.count)
        snap = _snapshot(client, args.bake)
        if args.json:
            print(json.dumps(snap, indent=2))
            return 0
        console = Console()
        if not console.is_terminal:
            console = Console(width=max(console.width, 140))
        if args.once or not console.is_terminal:
            console.print(_table(snap))
            return 0
        try:
            with Live(_table(snap), console=console, refresh_per_second=4) as live:
                while True:
                    time.sleep(max(0.2, args.interval))
                    live.update(_table(_snapshot(client, args.bake)))
        except KeyboardInterrupt:
            return 0
