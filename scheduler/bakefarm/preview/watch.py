"""``bakefarm preview --watch``: a new preview on every save of a zone file.

The zone files are polled (modification time and size of every file under ``zones/``, five times
a second; hidden files and editor backups ``*~``, ``*.swp`` are ignored): no file-watching
dependency, and it works the same on network drives.  A save starts a quiet period; every further
change restarts it, and when nothing changed for ``debounce`` seconds (0.5) the working copy is
planned again (:func:`bakefarm.preview.changes.find_changes`):

- an invalid file: its validate line is printed and the running preview goes on (the next save
  tries again);
- nothing changed any more (the edit was undone): the running bakes are cancelled;
- otherwise a new run is submitted, then the bakes of the previous run that the new one does not
  share (the farm dedupes equal inputs onto the same bake) are cancelled.

Ctrl-C (or SIGTERM, see command.py) ends the watch and cancels the bakes still running.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

from ..zones import AssetError
from .changes import Plan
from .run import PreviewRun

__all__ = ["snapshot", "Watch"]

IGNORED_SUFFIXES = ("~", ".swp", ".swx", ".tmp", ".part")


def snapshot(zones: Path) -> dict[str, tuple[int, int]]:
    """{relative path: (mtime_ns, size)} of the files under ``zones``."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(zones):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for name in filenames:
            if name.startswith(".") or name.endswith(IGNORED_SUFFIXES):
                continue
            p = os.path.join(dirpath, name)
            try:
                st = os.stat(p)
            except FileNotFoundError:
                continue
            out[os.path.relpath(p, zones)] = (st.st_mtime_ns, st.st_size)
    return out


class Watch:
    def __init__(self, zones_dir: Path, make_plan: Callable[[], Plan], make_run: Callable[[Plan], PreviewRun],
                 say: Callable[[str], None], *, debounce: float = 0.5, poll: float = 0.2,
                 clock: Callable[[], float] = time.monotonic):
        self.zones_dir = zones_dir
        self.make_plan, self.make_run, self.say = make_plan, make_run, say
        self.debounce, self.poll, self.clock = debounce, poll, clock
        self.run: PreviewRun | None = None
        self.runs = 0

    def _submit(self) -> None:
        try:
            plan = self.make_plan()
        except AssetError as e:
            self.say(f"{e} (waiting for the next save)")
            return
        old = self.run
        if not plan.selected:
            self.say("nothing changed against the check-in at HEAD")
            if old is not None:
                gone = old.cancel()
                if gone:
                    self.say(f"cancelled {len(gone)} bake{'s' if len(gone) != 1 else ''} of the previous run")
            self.run = None
            return
        run = self.make_run(plan)
        run.start()
        self.runs += 1
        self.run = run
        if old is not None:
            keep = set(run.bake_ids())
            gone = [b for b in old.cancel_candidates() if b not in keep]
            gone = old.cancel_ids(gone)
            if gone:
                self.say(f"cancelled {len(gone)} bake{'s' if len(gone) != 1 else ''} of the previous run")

    def _step_run(self) -> None:
        if self.run is None:
            return
        if self.run.step():
            self.run.progress.clear()
            for f in self.run.failures:
                self.say(f"did not finish: {f}")
            self.say("watching for saves (Ctrl-C ends)")
            self.run = None

    def loop(self, stop: Callable[[], bool] = lambda: False) -> None:
        """Watch until ``stop()`` (or KeyboardInterrupt); the running bakes are cancelled at the end."""
        snap = snapshot(self.zones_dir)
        self._submit()
        if self.run is None:
            self.say("watching for saves (Ctrl-C ends)")
        quiet_since: float | None = None
        try:
            while not stop():
                time.sleep(self.poll)
                self._step_run()
                now = snapshot(self.zones_dir)
                if now != snap:
                    snap = now
                    quiet_since = self.clock()
                elif quiet_since is not None and self.clock() - quiet_since >= self.debounce:
                    quiet_since = None
                    self._submit()
        finally:
            if self.run is not None:
                gone = self.run.cancel()
                if gone:
                    self.say(f"stopped: cancelled {len(gone)} running bake{'s' if len(gone) != 1 else ''}")
