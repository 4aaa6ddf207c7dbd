"""Errors for people: every ``bakefarm`` command that meets a down scheduler, a wrong token, an
unknown bake id, a database it cannot open or a repository it cannot read prints ONE line on
stderr naming the flag or environment variable to fix, exits non-zero (1 at run time, 2 for bad
usage), and never a traceback.  Everything is real: the console script as a subprocess, a real
uvicorn farm (SQLite and PostgreSQL), a closed loopback port, a read-only mount, real git."""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "farm"))

from farmkit import BAKEFARM, SUBMIT_TOKEN, WORKER_TOKEN, db_url, make_zone, postgres, start_farm, submit_zone  # noqa: E402,F401

from bakefarm.cli import build_parser  # noqa: E402

TOKENS = ["--worker-token", WORKER_TOKEN, "--submit-token", SUBMIT_TOKEN]


def run(*args, env=None, timeout=120) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("BAKEFARM_") or k == "BAKEFARM_WORKER"}
    return subprocess.run([BAKEFARM, *args], capture_output=True, text=True, timeout=timeout,
                          env={**clean, **(env or {})})


def one_error_line(r: subprocess.CompletedProcess, code: int, *must_name: str) -> str:
    """The run failed with ``code`` and said so in exactly one line that names each of ``must_name``."""
    lines = r.stderr.strip().splitlines()
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{r.stderr}"
    assert r.returncode == code, (r.returncode, r.stderr)
    line = lines[0]
    assert line.startswith("bakefarm: error: "), line
    for name in must_name:
        assert name in line, f"{name!r} not in: {line}"
    return line


def closed_port() -> int:
    """A loopback port nobody listens on (bound then closed: connecting is refused)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def help_lines() -> dict[str, str]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {a.dest: a.help for a in action._choices_actions}


# --------------------------------------------------------------------------- the command list


def test_bare_bakefarm_and_help_list_every_command_with_its_description():
    helps = help_lines()
    assert set(helps) == set(subcommands()) and len(helps) >= 12
    bare = run()
    assert bare.returncode == 2 and "Traceback" not in bare.stderr
    full = run("--help")
    assert full.returncode == 0
    for text in (bare.stderr, full.stdout):
        lines = text.splitlines()
        for name, help_text in helps.items():
            assert help_text, f"command {name} has no description"
            # one line: the name, then its description
            assert any(ln.split() and ln.split()[0] == name and help_text in ln for ln in lines), (name, text)


# --------------------------------------------------------------------------- no scheduler


# every command that talks to the scheduler, and what else it needs to get that far
def _server_commands(zone: Path, worker: Path) -> dict[str, list[str]]:
    return {
        "preview": ["preview", "--repo", str(_clone_with_a_new_zone(zone)), "--token", SUBMIT_TOKEN],
        "status": ["status"],
        "status --json": ["status", "--json"],
        "status --bake": ["status", "--bake", "abc123"],
        "submit": ["submit", str(zone), "--tod", "noon", "--token", SUBMIT_TOKEN],
        "submit --wait": ["submit", str(zone), "--products", "height", "--wait", "--token", SUBMIT_TOKEN],
        "cancel": ["cancel", "abc123", "--token", SUBMIT_TOKEN],
        "worker": ["worker", "--count", "2", "--worker", str(worker)],  # token: BAKEFARM_WORKER_TOKEN
    }


def _clone_with_a_new_zone(zone: Path) -> Path:
    """A git repository beside the zone's folder (``<tmp>/clone``) holding a copy of ``zone`` in
    zones/, uncommitted (a new zone: changed against a HEAD with nothing baked), so
    ``bakefarm preview`` gets as far as the scheduler.  Made only for a real zone: the coverage
    test passes its tmp_path and reads the command names alone."""
    import shutil

    root = zone.parent.parent / "clone"
    if (zone / "zone.toml").is_file() and not (root / ".git").exists():
        shutil.copytree(zone, root / "zones" / zone.name)
        env = {**os.environ, "GIT_AUTHOR_NAME": "a", "GIT_AUTHOR_EMAIL": "a@b.invalid", "GIT_COMMITTER_NAME": "a",
               "GIT_COMMITTER_EMAIL": "a@b.invalid", "GIT_CONFIG_NOSYSTEM": "1"}
        for argv in (["init", "-q", "-b", "main"], ["commit", "-q", "--allow-empty", "-m", "start"]):
            subprocess.run(["git", *argv], cwd=root, env=env, check=True, capture_output=True)
    return root


def test_every_command_with_a_server_option_is_checked_against_a_down_server(tmp_path, worker):
    with_server = {name for name, p in subcommands().items()
                   if any("--server" in a.option_strings for a in p._actions)}
    checked = {argv[0] for argv in _server_commands(tmp_path, worker).values()}
    assert with_server == checked, \
        f"commands with --server not covered by the down-server test: {with_server - checked}"


@pytest.mark.parametrize("how", ["flag", "env"])
def test_down_server_is_one_line_naming_the_server_setting(tmp_path, worker, how):
    zone = make_zone(tmp_path / "zones")
    url = f"http://127.0.0.1:{closed_port()}"
    tokens = {"BAKEFARM_WORKER_TOKEN": WORKER_TOKEN}  # (--token would add a warning line: argv is public)
    for what, argv in _server_commands(zone, worker).items():
        if how == "flag":
            r = run(*argv, "--server", url, env=tokens)
        elif what in ("status", "submit", "worker"):  # the variable is read in one place (_server)
            r = run(*argv, env={**tokens, "BAKEFARM_SERVER": url})
        else:
            continue
        line = one_error_line(r, 1, url, "connection refused", "--server", "BAKEFARM_SERVER", "bakefarm serve")
        assert what.split()[0] in ("status", "submit", "cancel", "worker", "preview"), line


def test_server_url_without_scheme_is_a_usage_error():
    line = one_error_line(run("status", "--server", "127.0.0.1:8600"), 2, "--server", "BAKEFARM_SERVER")
    assert "http://" in line


def test_a_server_that_never_answers_is_a_timeout_naming_the_setting():
    """A real socket that accepts and never answers, a real httpx timeout, mapped by the same
    function cli.main uses (the CLI's own timeout is 60 s: too long for a test)."""
    import httpx

    from bakefarm.cli_errors import describe

    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)
    url = f"http://127.0.0.1:{silent.getsockname()[1]}"
    try:
        with httpx.Client(timeout=0.5) as c:
            with pytest.raises(httpx.TimeoutException) as got:
                c.get(url + "/api/v1/bakes")
    finally:
        silent.close()
    err = describe(got.value)
    assert err is not None and err.exit_code == 1
    assert str(err) == (f"cannot reach the scheduler at {url} (no answer: timed out): start it with "
                        "`bakefarm serve`, or point --server / BAKEFARM_SERVER at it")


# --------------------------------------------------------------------------- a real farm


def test_wrong_tokens_are_one_line_naming_the_token_setting(start_farm, tmp_path, worker):
    farm = start_farm()
    zone = make_zone(tmp_path / "zones")
    env = {"BAKEFARM_SERVER": farm.url}
    bad = "not-the-token-0000"
    cases = [
        (["submit", str(zone), "--products", "height", "--token", bad], "BAKEFARM_SUBMIT_TOKEN", "401"),
        (["submit", str(zone), "--products", "height", "--token", WORKER_TOKEN], "BAKEFARM_SUBMIT_TOKEN", "403"),
        (["cancel", "0" * 32, "--token", bad], "BAKEFARM_SUBMIT_TOKEN", "401"),
        # the worker's token from the environment (--token would add a warning: argv is public)
        (["worker", "--worker", str(worker)], "BAKEFARM_WORKER_TOKEN", "401", bad),
        (["worker", "--worker", str(worker)], "BAKEFARM_WORKER_TOKEN", "403", SUBMIT_TOKEN),
    ]
    for argv, env_name, status, *worker_token in cases:
        extra = {"BAKEFARM_WORKER_TOKEN": worker_token[0]} if worker_token else {}
        line = one_error_line(run(*argv, env={**env, **extra}), 1, "--token", env_name, f"HTTP {status}", farm.url)
        assert "refused the token" in line
    # the token from the environment: the same line
    r = run("submit", str(zone), "--products", "height", env={**env, "BAKEFARM_SUBMIT_TOKEN": bad})
    one_error_line(r, 1, "--token", "BAKEFARM_SUBMIT_TOKEN", "HTTP 401")
    # no token at all: a usage error before anything is sent
    one_error_line(run("cancel", "abc", env=env), 2, "--token", "BAKEFARM_SUBMIT_TOKEN")
    one_error_line(run("worker", "--worker", str(worker), env=env), 2, "--token", "BAKEFARM_WORKER_TOKEN")
    # the worker probe created no worker
    import httpx

    assert httpx.get(farm.url + "/api/v1/workers", timeout=60).json() == []


def test_bake_ids_short_in_the_table_full_in_json_any_unique_prefix_taken(start_farm, tmp_path):
    farm = start_farm()
    zone = make_zone(tmp_path / "zones")
    env = {"BAKEFARM_SERVER": farm.url, "BAKEFARM_SUBMIT_TOKEN": SUBMIT_TOKEN}
    # bakes until two share a first character (16 hex digits: at most 17 bakes)
    bakes: list[str] = []
    while len({b[0] for b in bakes}) == len(bakes):
        bakes += [b["bake_id"] for b in submit_zone(farm.url, zone, None, ("height",), force=True)]
    first = {}
    for b in bakes:
        first.setdefault(b[0], []).append(b)
    shared = next(ids for ids in first.values() if len(ids) > 1)
    alone = min(bakes, key=lambda b: sum(o.startswith(b[:6]) for o in bakes))
    assert sum(o.startswith(alone[:6]) for o in bakes) == 1

    import json

    r = run("status", "--json", env=env)
    assert r.returncode == 0 and {b["bake_id"] for b in json.loads(r.stdout)["bakes"]} == set(bakes)
    table = run("status", "--once", env=env)
    assert table.returncode == 0 and all(b[:8] in table.stdout and b not in table.stdout for b in bakes)

    # a prefix (as the table shows it) works for status --bake and cancel
    r = run("status", "--bake", alone[:8], "--json", env=env)
    assert r.returncode == 0 and json.loads(r.stdout)["bake"]["bake_id"] == alone
    r = run("status", "--bake", alone[:6].upper(), "--once", env=env)
    assert r.returncode == 0 and alone in r.stdout
    r = run("cancel", alone[:8], env=env)
    assert r.returncode == 0 and r.stdout.strip() == f"bake {alone}: cancelled", r.stdout + r.stderr

    # ambiguous: one line listing the candidates; unknown: one line; not an id: a usage error
    for argv in (["status", "--bake", shared[0][0]], ["cancel", shared[0][0]]):
        line = one_error_line(run(*argv, env=env), 1, "ambiguous", *shared)
    unknown = next(c for c in "0123456789abcdef" if c not in first) if len(first) < 16 else None
    if unknown is not None:
        one_error_line(run("status", "--bake", unknown * 4, env=env), 1, f"no bake id starts with {unknown * 4}",
                       "bakefarm status")
    one_error_line(run("cancel", "not-an-id", env=env), 2, "not a bake id")
    # a full id the scheduler does not know: its 404, one line
    missing = "f" * 31 + ("e" if not any(b == "f" * 32 for b in bakes) else "d")
    for argv in (["status", "--bake", missing], ["cancel", missing]):
        line = one_error_line(run(*argv, env=env), 1, f"no bake {missing}", "HTTP 404", "bakefarm status")
    # already cancelled: the scheduler's 409 in one line
    line = one_error_line(run("cancel", alone, env=env), 1, "HTTP 409")
    assert "already" in line


# --------------------------------------------------------------------------- serve: the database


def test_serve_with_a_database_it_cannot_open_is_one_line_naming_db(tmp_path):
    data = ["--port", "0", "--data", str(tmp_path / "farm"), *TOKENS]
    down = f"postgresql://postgres:secret@127.0.0.1:{closed_port()}/farm"
    line = one_error_line(run("serve", *data, "--db", down), 1, "--db", "BAKEFARM_DB_URL", "Connection refused",
                          "start the database server")
    assert "secret" not in line  # the password is not printed
    r = run("serve", *data, env={"BAKEFARM_DB_URL": down})
    one_error_line(r, 1, "--db", "BAKEFARM_DB_URL")
    # a SQLite file whose folder cannot be made (its parent is a file)
    (tmp_path / "a-file").write_text("x")
    one_error_line(run("serve", *data, "--db", str(tmp_path / "a-file" / "farm.db")), 1, "--db",
                   "BAKEFARM_DB_URL", str(tmp_path / "a-file"))
    # an unknown database kind
    one_error_line(run("serve", *data, "--db", "mysql://farm@127.0.0.1/farm"), 2, "--db", "BAKEFARM_DB_URL")
    # a blob store folder that cannot be made, an unknown kind of store
    one_error_line(run("serve", *data, "--store", str(tmp_path / "a-file" / "blobs")), 1, "--store",
                   "BAKEFARM_STORE", "Not a directory")
    one_error_line(run("serve", *data, "--store", "ftp://blobs"), 2, "--store", "BAKEFARM_STORE")
    # bad settings name the flag and the variable
    line = one_error_line(run("serve", "--data", str(tmp_path / "farm"), "--worker-token", "short",
                              "--submit-token", SUBMIT_TOKEN), 2, "--worker-token", "BAKEFARM_WORKER_TOKEN")
    assert "at least 8" in line


def test_serve_with_sqlite_in_a_read_only_folder_is_one_line_naming_db(tmp_path):
    ro = tmp_path / "read-only"
    ro.mkdir()
    argv = [BAKEFARM, "serve", "--port", "0", "--data", str(tmp_path / "farm"), "--db", str(ro / "farm.db"), *TOKENS]
    if os.geteuid() == 0:  # root writes through mode bits: a read-only bind mount in a mount namespace
        cmd = ["unshare", "--mount", "sh", "-c", 'mount --bind -o ro "$0" "$0" && exec "$@"', str(ro), *argv]
    else:
        ro.chmod(0o555)
        cmd = argv
    env = {k: v for k, v in os.environ.items() if not k.startswith("BAKEFARM_")}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    line = one_error_line(r, 1, "--db", "BAKEFARM_DB_URL", str(ro / "farm.db"), "writable")
    assert "unable to open database file" in line
    assert not (ro / "farm.db").exists()


# --------------------------------------------------------------------------- watch: the repository


def test_watch_on_a_path_that_is_not_a_repository_or_an_unfetchable_url_is_one_line(tmp_path):
    not_repo = tmp_path / "just-a-folder"
    not_repo.mkdir()
    data = ["--data", str(tmp_path / "farm")]
    serve = ["--serve", f"--port 0 --worker-token {WORKER_TOKEN} --submit-token {SUBMIT_TOKEN}"]
    for argv in (["watch", str(not_repo), "--local", "--once", *data], ["watch", str(not_repo), *data, *serve]):
        one_error_line(run(*argv), 1, "not a git repository", "REPO", str(not_repo))
    gone = f"file://{tmp_path / 'no-such-remote.git'}"
    refused = f"http://127.0.0.1:{closed_port()}/assets.git"
    for url in (gone, refused):
        for argv in (["watch", url, "--local", "--once", *data], ["watch", url, *data, *serve]):
            one_error_line(run(*argv), 1, "REPO", "--branch", "fetch")
    # credentials in the URL are not printed
    line = one_error_line(run("watch", f"http://farm:hunter22@127.0.0.1:{closed_port()}/a.git", *data), 1, "REPO")
    assert "hunter22" not in line


def test_watch_of_a_repository_without_the_branch_checked_out_starts(tmp_path):
    """The check before starting does not refuse a good repository: --local --once on a bare
    repository with no zones processes nothing and exits 0."""
    bare = tmp_path / "assets.git"
    subprocess.run(["git", "init", "-q", "--bare", "-b", "main", str(bare)], check=True)
    r = run("watch", str(bare), "--local", "--once", "--data", str(tmp_path / "farm"))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr


# --------------------------------------------------------------------------- a running submit


def test_server_gone_during_submit_wait_is_one_line(start_farm, tmp_path):
    """The scheduler stops while `submit --wait` polls: one line, exit 1."""
    farm = start_farm()
    zone = make_zone(tmp_path / "zones")
    proc = subprocess.Popen([BAKEFARM, "submit", str(zone), "--products", "height", "--wait"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "BAKEFARM_SERVER": farm.url, "BAKEFARM_SUBMIT_TOKEN": SUBMIT_TOKEN,
                                 "PYTHONUNBUFFERED": "1"})
    # the bake is queued (no worker: it waits) -> stop the scheduler under it
    first = proc.stdout.readline()
    assert first.startswith("bake ") and "queued" in first, first
    stopper = threading.Thread(target=farm.stop)
    stopper.start()
    stopper.join(timeout=60)
    out, err = proc.communicate(timeout=120)
    r = subprocess.CompletedProcess(proc.args, proc.returncode, first + out, err)
    one_error_line(r, 1, farm.url, "--server", "BAKEFARM_SERVER")


def test_a_server_that_is_not_the_scheduler_is_one_line_naming_the_server_setting(tmp_path):
    """--server pointing at some other web server (Python's http.server on loopback)."""
    import http.server

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    t = threading.Thread(target=httpd.serve_forever, daemon=True)
    t.start()
    url = f"http://127.0.0.1:{httpd.server_address[1]}"
    try:
        for argv in (["status"], ["cancel", "abc123", "--token", SUBMIT_TOKEN]):
            line = one_error_line(run(*argv, "--server", url), 1, url, "--server", "BAKEFARM_SERVER", "HTTP 404")
            assert "not as the scheduler does" in line and "<" not in line  # no HTML in the line
    finally:
        httpd.shutdown()
        httpd.server_close()
