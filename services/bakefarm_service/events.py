"""The farm's event stream: ``GET /api/v1/events``, Server-Sent Events (text/event-stream).

Every transition the queue commits (``Farm.on_event(kind, fields)``: a job leased, done,
requeued or failed, a bake created, done, failed or cancelled, a worker registered, signed
off or blocklisted ...) goes to every connected client as one SSE message::

    id: 42
    event: done
    data: {"seq": 42, "kind": "done", "ts": "2026-12-24T11:00:00.125Z", "bake_id": "...", "job_id": "...", ...}

The farm never waits for a client: ``publish`` is called after the transaction committed, on
whichever thread committed it, and only schedules a hand-off to the event loop, which appends
the message once to a ring of the last 1000; each client keeps a cursor into the ring (its
backlog is bounded by the ring) and is dropped when it falls out of it (its stream ends; a
client reconnects with ``Last-Event-ID`` and gets the missed events still in the ring, else it
reloads its view).  Clients write in batches, at most every ``coalesce_s`` (0.1 s).  A comment line
(``: keep-alive``) goes out every ``heartbeat_s`` seconds so proxies and clients see a live
connection.

Reading the stream needs a credential (``Authorization: Bearer``): the viewer token
(``BAKEFARM_VIEWER_TOKEN``, read-only), the submit token, an artist token or a worker session.
The workers' registration secret only registers (403).  The browser dashboard reads the stream
with ``fetch`` and the header (EventSource cannot send one): no token ever goes into a URL.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import time
from collections import deque
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import StreamingResponse

from .deps import Caller, Creds, identify
from .routers.common import API, errors
from .state import iso

__all__ = ["EventHub", "router", "ViewAuth"]

#: fields of the queue's events that never go out: internal row ids and lease ids (a lease id
#: names a worker's claim; the dashboard has no use for it)
_PRIVATE = frozenset({"job", "lease_id"})


class _Client:
    __slots__ = ("cursor", "dropped", "sent_at")

    def __init__(self, cursor: int):
        self.cursor = cursor  # the seq of the last message it was sent
        self.dropped = False
        self.sent_at = time.monotonic()


class EventHub:
    """The farm's events for the stream clients: one shared ring of the last ``ring`` messages
    and a cursor per client.  ``publish`` (any thread) costs the same for 0 or 1000 clients: it
    appends once.  While clients are connected one ticker wakes them all together at most every
    ``coalesce_s`` when there is news (or every ``heartbeat_s`` for a keep-alive comment), and
    each sends what it has not sent yet in one write: 100 clients of a busy farm cost the event
    loop a thousand writes a second, not one per event and client.  A client that fell more than
    ``ring`` messages behind (it did not read) is dropped: its stream ends; the farm never waited
    for it."""

    def __init__(self, loop: asyncio.AbstractEventLoop, *, ring: int = 1000, heartbeat_s: float = 15.0,
                 coalesce_s: float = 0.1):
        self.loop = loop
        self.heartbeat_s = heartbeat_s
        self.coalesce_s = coalesce_s
        self._ring: deque[tuple[int, bytes]] = deque(maxlen=ring)
        self._clients: set[_Client] = set()
        self._seq = 0
        self._tick = asyncio.Event()
        self._ticker: asyncio.Task | None = None
        self.dropped_total = 0
        self.closed = False
        #: events published per kind since the start (the farm's history reads them: history.py)
        self.counts: dict[str, int] = {}

    @property
    def clients(self) -> int:
        return len(self._clients)

    @property
    def seq(self) -> int:
        return self._seq

    # ------------------------------------------------------------------ producer side
    def publish(self, kind: str, fields: dict) -> None:
        """Called by the queue after a commit, on any thread: hand the event to the loop."""
        ts = time.time()
        try:
            self.loop.call_soon_threadsafe(self._append, kind, fields, ts)
        except RuntimeError:  # loop closed
            pass

    def _append(self, kind: str, fields: dict, ts: float) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self._seq += 1
        seq = self._seq
        data = {"seq": seq, "kind": kind, "ts": iso(ts)}
        data.update((k, v) for k, v in fields.items() if k not in _PRIVATE)
        text = json.dumps(data, separators=(",", ":"), default=str)
        self._ring.append((seq, f"id: {seq}\nevent: {kind}\ndata: {text}\n\n".encode()))

    def _wake(self) -> None:
        tick, self._tick = self._tick, asyncio.Event()
        tick.set()

    async def _run_ticker(self) -> None:
        seen, beat = self._seq, time.monotonic()
        while self._clients and not self.closed:
            await asyncio.sleep(self.coalesce_s)
            now = time.monotonic()
            if self._seq != seen or now - beat >= self.heartbeat_s:
                seen = self._seq
                if now - beat >= self.heartbeat_s:
                    beat = now
                self._wake()
        self._ticker = None

    def close(self) -> None:
        """End every stream (the scheduler stops)."""
        self.closed = True
        for c in self._clients:
            c.dropped = True
        self._wake()

    # ------------------------------------------------------------------ consumer side
    def subscribe(self, last_event_id: int | None = None) -> _Client:
        """A new client; with ``last_event_id`` it first gets the later messages still in the ring."""
        cursor = self._seq
        if last_event_id is not None and last_event_id < self._seq:
            oldest = self._ring[0][0] if self._ring else self._seq + 1
            cursor = max(last_event_id, oldest - 1)
        c = _Client(cursor)
        self._clients.add(c)
        if self._ticker is None and not self.closed:
            self._ticker = asyncio.get_running_loop().create_task(self._run_ticker())
        return c

    def unsubscribe(self, c: _Client) -> None:
        self._clients.discard(c)

    def _since(self, c: _Client) -> bytes | None:
        """The messages after the client's cursor (and moves it), None when it fell out of the ring."""
        if c.cursor >= self._seq:
            return b""
        oldest = self._ring[0][0]
        if c.cursor + 1 < oldest:
            return None
        out = b"".join(m for _, m in itertools.islice(self._ring, c.cursor + 1 - oldest, None))
        c.cursor = self._seq
        return out

    async def open_stream(self, last_event_id: int | None = None):
        """The stream of a new client, subscribed when the response starts (a request that ends
        before that leaves nothing behind)."""
        c = self.subscribe(last_event_id)
        inner = self.stream(c)
        try:
            async for chunk in inner:
                yield chunk
        finally:
            self.unsubscribe(c)
            await inner.aclose()

    async def stream(self, c: _Client):
        hello = json.dumps({"seq": self._seq, "kind": "hello", "ts": iso(time.time())}, separators=(",", ":"))
        yield f"retry: 2000\nevent: hello\ndata: {hello}\n\n".encode()
        try:
            while not c.dropped and not self.closed:
                batch = self._since(c)
                if batch is None:  # it fell behind the ring: it did not read
                    c.dropped = True
                    self.dropped_total += 1
                    break
                now = time.monotonic()
                if batch:
                    c.sent_at = now
                    yield batch
                elif now - c.sent_at >= self.heartbeat_s:
                    c.sent_at = now
                    yield b": keep-alive\n\n"
                if c.dropped or self.closed:  # closed while it was writing
                    break
                await self._tick.wait()
        finally:
            self.unsubscribe(c)


# ---------------------------------------------------------------------- who may read


async def _viewer(request: Request, creds: Creds) -> Caller:
    caller = identify(request.app.state.farm, creds)
    if caller.kind == "register":
        raise HTTPException(403, detail="the workers' registration token only registers workers: read the farm "
                                        "with the viewer token (BAKEFARM_VIEWER_TOKEN), the submit token, an "
                                        "artist token or a worker session")
    return caller


ViewAuth = Annotated[Caller, Depends(_viewer)]

router = APIRouter(prefix=API, tags=["events"])

_DESCRIPTION = """\
The farm's transitions as Server-Sent Events, live: one message per committed transition
(`id: <seq>`, `event: <kind>`, `data: <one JSON object>` with `seq`, `kind`, `ts` and the
transition's fields). Kinds: `hello` (first message: the current `seq`), `bake_created`,
`leased`, `done`, `result_identical`, `requeued`, `released`, `failed`, `bake_assembling`,
`bake_done`, `bake_failed`, `bake_cancelled`, `bake_waiting`, `assembly_deferred`,
`worker_registered`, `worker_signed_off`, `worker_blocklisted`, `leases_extended`,
`artist_added`, `artist_revoked`. A `: keep-alive` comment every 15 s. Messages go out in
batches, at most every 0.1 s. A client that falls 1000 messages behind is disconnected;
reconnect with `Last-Event-ID` to get the missed events that are still in the scheduler's
ring of the last 1000. Needs the viewer token, the submit token, an artist token or a worker
session (not the registration token: 403). Browsers read it with fetch and the Authorization
header (EventSource cannot set headers), never with a token in the URL."""


@router.get("/events", operation_id="streamEvents", summary="The farm's event stream (Server-Sent Events)",
            description=" ".join(_DESCRIPTION.split()), response_class=StreamingResponse,
            responses={200: {"description": "an endless text/event-stream",
                             "content": {"text/event-stream": {"schema": {"type": "string"}}}},
                       **errors(401, 403, e403="the workers' registration token (it only registers)")})
async def stream_events(request: Request, _: ViewAuth) -> StreamingResponse:
    hub: EventHub = request.app.state.events
    last = request.headers.get("last-event-id", "")
    return StreamingResponse(hub.open_stream(int(last) if last.isdigit() else None), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
