"""uvicorn's httptools protocol with an answer's status line, headers and body sent in one
``send``: uvicorn writes the head when the app starts the response and the body when it sends
it, two system calls (and two wake-ups of the client) for every answer -- 15 % of the
scheduler's CPU on the worker's tiny lease/heartbeat/upload cycle (docs/results.md,
"Dispatch").  The transport holds a first write until the end of the loop iteration; a second
write in the same iteration goes out with it at once.  Nothing waits longer than the current
iteration, so streams (the event stream, blob downloads) go out as before.
"""

from __future__ import annotations

import asyncio

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

__all__ = ["CoalescingHttpToolsProtocol"]


class _CoalescingTransport:
    """A transport whose first write of a loop iteration waits for the next one (or the
    iteration's end); everything else is the real transport's."""

    __slots__ = ("_transport", "_loop", "_held")

    def __init__(self, transport: asyncio.Transport, loop: asyncio.AbstractEventLoop):
        self._transport, self._loop, self._held = transport, loop, None

    def write(self, data) -> None:
        if not data:
            return
        held = self._held
        if held is None:
            self._held = data
            self._loop.call_soon(self._flush)
        else:
            self._held = None
            self._transport.write(held + data)

    def _flush(self) -> None:
        held, self._held = self._held, None
        if held is not None and not self._transport.is_closing():
            self._transport.write(held)

    def writelines(self, lines) -> None:
        self.write(b"".join(lines))

    def get_write_buffer_size(self) -> int:
        return self._transport.get_write_buffer_size() + len(self._held or b"")

    def close(self) -> None:
        self._flush()
        self._transport.close()

    def write_eof(self) -> None:
        self._flush()
        self._transport.write_eof()

    def abort(self) -> None:
        self._held = None
        self._transport.abort()

    def __getattr__(self, name: str):  # get_extra_info, is_closing, pause_reading, ...
        return getattr(self._transport, name)


class CoalescingHttpToolsProtocol(HttpToolsProtocol):
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(_CoalescingTransport(transport, self.loop))  # type: ignore[arg-type]
