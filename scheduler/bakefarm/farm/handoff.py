"""The files an assembly just put into the store, kept in memory for the check-in in this process.

The scheduler's repository watcher checks in a bake's texture and previews right after its
assembly (:mod:`bakefarm.vcs.backend`): reading them back from the blob store, checking their
hashes and copying them to a folder first cost the last product of a commit tens of
milliseconds to seconds on a busy machine, on the critical path of a commit's check-in.  So
:func:`bakefarm.farm.assemble.publish` leaves the bytes of those files here, by their sha256,
and the watcher takes them from here when they are still here (the store otherwise).

Keyed by content hash, so a hit is the stored bytes by construction: :meth:`Handoff.keep` is
given the bytes that were hashed and put into the store, :meth:`Handoff.get` returns bytes
whose hash is the key.  Bounded: the oldest go first past ``limit_bytes``.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

__all__ = ["Handoff", "HANDOFF"]


class Handoff:
    def __init__(self, limit_bytes: int = 96 << 20):
        self.limit_bytes = limit_bytes
        self._blobs: OrderedDict[str, bytes] = OrderedDict()
        self._size = 0
        self._lock = threading.Lock()
        self.hits = 0  # blobs taken from memory instead of the store (a count to report)

    def keep(self, sha: str, data: bytes) -> None:
        """``data`` (whose sha256 is ``sha``) was just put into the store."""
        if len(data) > self.limit_bytes:
            return
        with self._lock:
            old = self._blobs.pop(sha, None)
            if old is not None:
                self._size -= len(old)
            self._blobs[sha] = data
            self._size += len(data)
            while self._size > self.limit_bytes:
                _, dropped = self._blobs.popitem(last=False)
                self._size -= len(dropped)

    def get(self, sha: str) -> bytes | None:
        """The bytes of blob ``sha`` if they are still held, else None (read the store)."""
        with self._lock:
            data = self._blobs.get(sha)
            if data is not None:
                self.hits += 1
            return data


#: the scheduler's one hand-off (the assembler and the watcher run in the same process)
HANDOFF = Handoff()
