"""``bakefarm status --follow``: the farm's transitions as they happen, one line each, read from
the scheduler's event stream (``GET /api/v1/events``, Server-Sent Events: the stream the
dashboard reads).  The stream needs a read credential: ``--token``, else the first of
``$BAKEFARM_VIEWER_TOKEN``, ``$BAKEFARM_SUBMIT_TOKEN``, ``$BAKEFARM_ARTIST_TOKEN``; it is sent
in the Authorization header, never in the URL.  A dropped connection is reopened with
``Last-Event-ID`` (the events missed meanwhile are replayed while the scheduler's ring still
holds them), after 0.5 s doubling to 10 s; ``--bake`` keeps one bake's events; ``--json``
prints each event as one JSON line.  Ends on Ctrl-C or SIGTERM (exit 0), or after ``--count``
events (for scripts and tests)."""

from __future__ import annotations

import json
import signal
import sys
import time
from collections.abc import Iterator

__all__ = ["follow", "format_event", "read_events", "TOKEN_ENVS"]

#: where the stream's credential comes from when --token is not given, in this order
TOKEN_ENVS = ("BAKEFARM_VIEWER_TOKEN", "BAKEFARM_SUBMIT_TOKEN", "BAKEFARM_ARTIST_TOKEN")
_SHOWN = ("job_id", "worker_id", "state", "outcome", "attempts", "failures", "seconds", "jobs", "zone", "product",
          "tod", "message", "detail")


def stream_token(args) -> tuple[str, str]:
    """(token, where it came from)."""
    from .cli_errors import UsageError
    from .farm_cli import token_and_source

    found = token_and_source(args, TOKEN_ENVS)
    if found is not None:
        return found
    raise UsageError("status --follow reads the event stream, which needs a read credential: pass --token or set "
                     + ", ".join(TOKEN_ENVS[:-1]) + " or " + TOKEN_ENVS[-1])


def read_events(lines: Iterator[str]) -> Iterator[tuple[str | None, str, dict]]:
    """(id, event, data) of each message of a text/event-stream (comments skipped)."""
    ident, event, data = None, "message", []
    for line in lines:
        if line == "":
            if data:
                try:
                    yield ident, event, json.loads("\n".join(data))
                except ValueError:
                    pass
            event, data = "message", []
            continue
        if line.startswith(":"):
            continue
        field, _, value = line.partition(":")
        value = value[1:] if value.startswith(" ") else value
        if field == "id":
            ident = value
        elif field == "event":
            event = value
        elif field == "data":
            data.append(value)


def format_event(d: dict, names: dict[str, str]) -> str:
    """One line: time, kind, bake, then the fields that say what happened."""
    parts = [d.get("ts", "")[11:23], d.get("kind", "?")]
    if d.get("bake_id"):
        parts.append(f"bake {d['bake_id'][:8]}")
    for k in _SHOWN:
        v = d.get(k)
        if v is None or v == "":
            continue
        if k == "worker_id":
            parts.append(f"worker {names.get(v) or v[:8]}")
        elif k == "job_id":
            parts.append(str(v))
        else:
            parts.append(f"{k}={v}")
    return " ".join(parts)


def follow(server: str, token: str, token_from: str, *, bake: str | None = None, as_json: bool = False,
           count: int | None = None, out=sys.stdout) -> int:
    import httpx

    from .cli_errors import CliError

    stop = {"now": False}

    def on_term(*_):
        stop["now"] = True
        raise KeyboardInterrupt

    try:  # SIGTERM ends it as Ctrl-C does (a follow started in the background by a script)
        old = signal.signal(signal.SIGTERM, on_term)
    except ValueError:  # not the main thread
        old = None
    headers = {"Authorization": f"Bearer {token}"}
    try:  # the names of the workers already registered (the stream names only the new ones)
        names = {w["worker_id"]: w["name"] for w in httpx.get(server + "/api/v1/workers", timeout=30.0).json()}
    except (httpx.HTTPError, ValueError, KeyError, TypeError):
        names = {}
    last, delay, shown = None, 0.5, 0
    try:
        while not stop["now"]:
            h = dict(headers)
            if last:
                h["Last-Event-ID"] = last
            try:
                with httpx.stream("GET", server + "/api/v1/events", headers=h,
                                  timeout=httpx.Timeout(30.0, read=60.0)) as r:
                    if r.status_code in (401, 403):
                        r.read()
                        detail = r.json().get("detail", "") if "json" in r.headers.get("content-type", "") else ""
                        raise CliError(f"status --follow: the scheduler at {server} refused the token from "
                                       f"{token_from} (HTTP {r.status_code}: {detail}): use the viewer token "
                                       "(BAKEFARM_VIEWER_TOKEN), the submit token or an artist token")
                    if r.status_code != 200:
                        raise httpx.TransportError(f"HTTP {r.status_code}")
                    delay = 0.5
                    for ident, event, d in read_events(r.iter_lines()):
                        last = ident or last
                        if event == "hello":
                            continue
                        if event == "worker_registered" and d.get("worker_id"):
                            names[d["worker_id"]] = d.get("name") or ""
                        if bake and d.get("bake_id") != bake:
                            continue
                        print(json.dumps(d, sort_keys=True) if as_json else format_event(d, names), file=out,
                              flush=True)
                        shown += 1
                        if count is not None and shown >= count:
                            return 0
            except httpx.TransportError as e:  # the scheduler restarted or the network dropped: reconnect
                print(f"# stream lost ({e}); reconnecting in {delay:.1f} s", file=sys.stderr, flush=True)
                time.sleep(delay)
                delay = min(10.0, delay * 2)
    except KeyboardInterrupt:
        return 0
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    return 0
