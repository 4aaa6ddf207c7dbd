"""The farm's event stream: ``GET /api/v1/events``, Server-Sent Events (text/event-stream).

Every transition the queue commits (``Farm.on_event(kind, fields)``: a job leased, done,
requeued or failed, a bake created, done, failed or cancelled, a worker registered, signed
off or blocklisted ...) goes to every connected client as one SSE message::

    id: 42
    event: done
    data: {"seq": 42, "kind": "done", "ts": "2026-12-24T11:00:00.125Z", "bake_id": "...", "job_id": "...", ...}

The farm never waits for a client: ``publish`` is called after the transaction committed, on
whichever thread committed it, and only schedules a hand-off to the event loop; each client has
a bounded queue (``EventHub.queue_max`` messages) and a client whose queue is full is dropped
(its stream ends; an EventSource-style client reconnects with ``Last-Event-ID`` and gets the
recent events it missed from a small ring, else it reloads its view).  A comment line
(``: keep-alive``) goes out every ``heartbeat_s`` seconds so proxies and clients see a live
connection.

Reading the stream needs a credential (``Authorization: Bearer``): the viewer token
(``BAKEFARM_VIEWER_TOKEN``, read-only), the submit token, an artist token or a worker session.
The workers' registration secret only registers (403).  The browser dashboard reads the stream
with ``fetch`` and the header (EventSource cannot send one): no token ever goes into a URL.
"""

from __future__ import annotations

import asyncio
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
    __slots__ = ("queue", "wake", "dropped")

    def __init__(self):
        self.queue: deque[bytes] = deque()
        self.wake = asyncio.Event()
        self.dropped = False


class EventHub:
    """Fan-out of the farm's events to the connected stream clients (thread-safe ``publish``)."""

    def __init__(self, loop: asyncio.AbstractEventLoop, *, queue_max: int = 1000, ring: int = 1000,
                 heartbeat_s: float = 15.0):
        self.loop = loop
        self.queue_max = queue_max
        self.heartbeat_s = heartbeat_s
        self._clients: set[_Client] = set()
        self._ring: deque[tuple[int, bytes]] = deque(maxlen=ring)
        self._seq = 0
        self.dropped_total = 0
        self.closed = False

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
            self.loop.call_soon_threadsafe(self._fanout, kind, fields, ts)
        except RuntimeError:  # loop closed
            pass

    def _fanout(self, kind: str, fields: dict, ts: float) -> None:
        self._seq += 1
        seq = self._seq
        data = {"seq": seq, "kind": kind, "ts": iso(ts)}
        data.update((k, v) for k, v in fields.items() if k not in _PRIVATE)
        text = json.dumps(data, separators=(",", ":"), default=str)
        msg = f"id: {seq}\nevent: {kind}\ndata: {text}\n\n".encode()
        self._ring.append((seq, msg))
        for c in tuple(self._clients):
            self._push(c, msg)

    def _push(self, c: _Client, msg: bytes) -> None:
        if c.dropped:
            return
        if len(c.queue) >= self.queue_max:  # a slow client: drop it, never wait for it
            c.dropped = True
            c.queue.clear()
            self.dropped_total += 1
            self._clients.discard(c)
        else:
            c.queue.append(msg)
        c.wake.set()

    def close(self) -> None:
        """End every stream (the scheduler stops)."""
        self.closed = True
        for c in tuple(self._clients):
            c.dropped = True
            c.wake.set()
        self._clients.clear()

    # ------------------------------------------------------------------ consumer side
    def subscribe(self, last_event_id: int | None = None) -> _Client:
        c = _Client()
        if last_event_id is not None and self._ring and last_event_id < self._seq:
            for seq, msg in self._ring:
                if seq > last_event_id:
                    self._push(c, msg)
        self._clients.add(c)
        return c

    def unsubscribe(self, c: _Client) -> None:
        self._clients.discard(c)

    async def stream(self, c: _Client):
        hello = json.dumps({"seq": self._seq, "kind": "hello", "ts": iso(time.time())}, separators=(",", ":"))
        yield f"retry: 2000\nevent: hello\ndata: {hello}\n\n".encode()
        try:
            while not c.dropped:
                if not c.queue:
                    c.wake.clear()
                    try:
                        await asyncio.wait_for(c.wake.wait(), self.heartbeat_s)
                    except TimeoutError:
                        yield b": keep-alive\n\n"
                        continue
                if c.dropped:
                    break
                batch = b"".join(c.queue)
                c.queue.clear()
                yield batch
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
`artist_added`, `artist_revoked`. A `: keep-alive` comment every 15 s. A client that falls
1000 messages behind is disconnected; reconnect with `Last-Event-ID` to get the missed events
that are still in the scheduler's ring of the last 1000. Needs the viewer token, the submit
token, an artist token or a worker session (not the registration token: 403). Browsers read it
with fetch and the Authorization header (EventSource cannot set headers), never with a token
in the URL."""


@router.get("/events", operation_id="streamEvents", summary="The farm's event stream (Server-Sent Events)",
            description=" ".join(_DESCRIPTION.split()), response_class=StreamingResponse,
            responses={200: {"description": "an endless text/event-stream",
                             "content": {"text/event-stream": {"schema": {"type": "string"}}}},
                       **errors(401, 403, e403="the workers' registration token (it only registers)")})
async def stream_events(request: Request, _: ViewAuth) -> StreamingResponse:
    hub: EventHub = request.app.state.events
    last = request.headers.get("last-event-id", "")
    client = hub.subscribe(int(last) if last.isdigit() else None)
    return StreamingResponse(hub.stream(client), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
