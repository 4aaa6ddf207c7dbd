"""Turnaround in the terminal: one line, rewritten in place, with an estimate of the time left.

On a terminal (stderr is a TTY) the line is redrawn at most 4 times a second
(``preview harbour: 2/5 bakes landed, 63 %, ETA 4 s``); otherwise a plain line is printed only when
something changes state (a bake starts, lands, fails), so logs and pipes stay readable.  The ETA
is the time since the first progress was seen, scaled by the fraction left; before any progress
it is unknown (``ETA --``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

__all__ = ["Progress", "eta_text"]


def eta_text(seconds: float | None) -> str:
    if seconds is None:
        return "ETA --"
    if seconds < 60:
        return f"ETA {max(0.0, seconds):.0f} s"
    return f"ETA {seconds // 60:.0f} min {seconds % 60:02.0f} s"


class Progress:
    def __init__(self, stream=None, *, tty: bool | None = None, clock: Callable[[], float] = time.monotonic):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.clock = clock
        self._started: float | None = None
        self._start_fraction = 0.0
        self._drawn = 0.0
        self._width = 0
        self._states: dict[str, str] = {}

    def reset(self) -> None:
        self._started = None
        self._start_fraction = 0.0
        self._states = {}

    def eta(self, fraction: float) -> float | None:
        now = self.clock()
        if fraction <= 0.0:
            return None
        if self._started is None:
            self._started, self._start_fraction = now, fraction
            return None
        gained = fraction - self._start_fraction
        if gained <= 0:
            return None
        return (now - self._started) * (1.0 - fraction) / gained

    def update(self, label: str, rows: Sequence[dict], landed: int) -> None:
        """``rows``: the bakes of the stage now running (``GET /bakes/{id}`` answers)."""
        total = sum(max(1, r.get("jobs") or 1) for r in rows)
        frac = sum(r["progress"]["fraction"] * max(1, r.get("jobs") or 1) for r in rows) / total if rows else 1.0
        eta = self.eta(frac)
        line = f"preview {label}: {landed}/{len(rows)} bakes landed, {100 * frac:.0f} %, {eta_text(eta)}"
        if self.tty:
            now = self.clock()
            if now - self._drawn < 0.25 and landed < len(rows):
                return
            self._drawn = now
            pad = max(0, self._width - len(line))
            self.stream.write("\r" + line + " " * pad)
            self._width = len(line)
            self.stream.flush()
            return
        changed = False
        for r in rows:
            if self._states.get(r["bake_id"]) != r["state"]:
                self._states[r["bake_id"]] = r["state"]
                changed = True
        if changed:
            print(line, file=self.stream, flush=True)

    def clear(self) -> None:
        """End the in-place line before other output."""
        if self.tty and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0
