"""The farm's one state vocabulary: job, bake, worker, attempt and watcher-product states.

Every state is a :class:`enum.StrEnum` (its value is the string stored in the database, sent
in the API and written in the watcher's ``state.json``), and every state machine has one
transition table, the allowed ``(from, to)`` pairs.  Code that changes a state calls
:meth:`Transitions.check` first (for a conditional SQL update whose ``from`` is fixed in the
statement, once where the statement is defined), so a transition that is not in the table is
a bug that stops at once (:class:`IllegalTransition`) instead of a row in a state nobody
expects.  docs/farm.md draws the tables.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum
from typing import Generic, TypeVar

__all__ = ["JobState", "BakeState", "WorkerState", "AttemptOutcome", "ProductStage", "BackendState",
           "Transitions", "IllegalTransition", "JOB_TRANSITIONS", "BAKE_TRANSITIONS",
           "WORKER_TRANSITIONS", "PRODUCT_TRANSITIONS", "ACTIVE_BAKE_STATES", "FINAL_BAKE_STATES"]


class JobState(StrEnum):
    """One slice job (a tile of one product at one level)."""

    QUEUED = "queued"
    LEASED = "leased"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


class BakeState(StrEnum):
    """One bake: (zone, time of day, product, source), owning its jobs."""

    QUEUED = "queued"
    RUNNING = "running"
    ASSEMBLING = "assembling"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


class WorkerState(StrEnum):
    """What the farm says of a worker (derived from ``signed_off``, ``last_seen`` and its lease)."""

    ONLINE = "online"
    BUSY = "busy"
    LOST = "lost"  # not seen for more than a lease: its lease would have expired
    SIGNED_OFF = "signed_off"


class AttemptOutcome(StrEnum):
    """How one lease of a job ended (``attempts.outcome``; NULL while it runs)."""

    DONE = "done"
    FAILED = "failed"
    BAD_INPUT = "bad_input"
    REJECTED = "rejected"
    EXPIRED = "expired"
    RELEASED = "released"
    CANCELLED = "cancelled"


class ProductStage(StrEnum):
    """A product the watcher (bakefarm.vcs) has in flight, and how it leaves ``state.json``.

    Only BAKING and READY are stored; the other three end the entry (it is removed)."""

    BAKING = "baking"  # submitted to the backend, not finished
    READY = "ready"  # baked (or found in the cache): waits for its commit's check-in
    CHECKED_IN = "checked_in"
    SUPERSEDED = "superseded"  # a newer commit changed its inputs, or its zone was deleted
    FAILED = "failed"  # invalid inputs, the bake failed, or its result was unusable


class BackendState(StrEnum):
    """What a watcher backend (bakefarm.vcs.backend) says of one of its bakes."""

    RUNNING = "running"  # queued, running or assembling
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"
    LOST = "lost"  # the backend does not know it (a local backend restarted): submit again


S = TypeVar("S", bound=StrEnum)


class IllegalTransition(RuntimeError):
    """A state change that is not in its machine's table: a bug in the caller."""


class Transitions(Generic[S]):
    """One state machine: its states, the states a thing may start in, the allowed moves."""

    def __init__(self, name: str, states: type[S], initial: Iterable[S], moves: Iterable[tuple[S, S]]):
        self.name = name
        self.states = states
        self.initial: frozenset[S] = frozenset(initial)
        self.moves: frozenset[tuple[S, S]] = frozenset(moves)
        for a, b in self.moves:
            if not isinstance(a, states) or not isinstance(b, states):  # pragma: no cover - table typo
                raise TypeError(f"{name}: {a!r} -> {b!r} is not a pair of {states.__name__}")

    def allowed(self, frm: S | str | None, to: S | str) -> bool:
        to = self.states(to)
        if frm is None:
            return to in self.initial
        return (self.states(frm), to) in self.moves

    def check(self, frm: S | str | None, to: S | str) -> S:
        """``to`` (as the enum) if ``frm -> to`` is allowed (``frm`` None: a new thing);
        IllegalTransition otherwise, also for a value that is no state of this machine."""
        try:
            ok = self.allowed(frm, to)
        except ValueError:
            raise IllegalTransition(f"{self.name}: {frm!r} -> {to!r}: not a {self.states.__name__}") from None
        if not ok:
            what = f"a new {self.name} cannot start {to}" if frm is None else f"{self.name} {frm} -> {to}"
            raise IllegalTransition(f"{what}: not in the {self.name} transition table (bakefarm.states)")
        return self.states(to)

    def sources(self, to: S) -> tuple[S, ...]:
        """The states ``to`` may be reached from (for a conditional update's WHERE)."""
        return tuple(sorted((a for a, b in self.moves if b == to), key=list(self.states).index))

    def final(self) -> tuple[S, ...]:
        """States nothing leaves."""
        leave = {a for a, _ in self.moves}
        return tuple(s for s in self.states if s not in leave)


J, B, W, P = JobState, BakeState, WorkerState, ProductStage

JOB_TRANSITIONS: Transitions[JobState] = Transitions("job", JobState, [J.QUEUED], [
    (J.QUEUED, J.LEASED),  # lease
    (J.LEASED, J.DONE),  # the worker's result verified
    (J.LEASED, J.QUEUED),  # failure, rejected upload, lease expiry, release, sign-off
    (J.QUEUED, J.DONE),  # a late upload of an expired lease; results adopted from an earlier bake
    (J.QUEUED, J.FAILED),  # max_attempts, bad input, no online worker may take it
    (J.QUEUED, J.CANCELLED),  # the bake is cancelled, superseded or failed
    (J.LEASED, J.CANCELLED),  # the bake is cancelled or failed (the worker's heartbeat says abort)
    (J.DONE, J.QUEUED),  # assembly refused its stored result
    (J.DONE, J.FAILED),  # ... at max_attempts
])

BAKE_TRANSITIONS: Transitions[BakeState] = Transitions("bake", BakeState, [B.QUEUED, B.FAILED], [
    (B.QUEUED, B.RUNNING),  # first lease
    (B.QUEUED, B.ASSEMBLING),  # every job done without a lease (adopted results, late uploads)
    (B.RUNNING, B.ASSEMBLING),  # every job done
    (B.QUEUED, B.DONE),  # ... of a bake the farm does not assemble (synthetic, the benchmark)
    (B.RUNNING, B.DONE),
    (B.ASSEMBLING, B.DONE),  # assembled
    (B.ASSEMBLING, B.RUNNING),  # assembly refused a job's result: the job is baked again
    (B.QUEUED, B.FAILED),  # a job failed
    (B.RUNNING, B.FAILED),
    (B.ASSEMBLING, B.FAILED),  # assembly failed, or a refused job reached max_attempts
    (B.QUEUED, B.CANCELLED),  # cancelled, or superseded by a newer commit
    (B.RUNNING, B.CANCELLED),
    (B.ASSEMBLING, B.CANCELLED),
])

WORKER_TRANSITIONS: Transitions[WorkerState] = Transitions("worker", WorkerState, [W.ONLINE], [
    (W.ONLINE, W.BUSY), (W.BUSY, W.ONLINE),  # lease / result, failure, expiry
    (W.ONLINE, W.LOST), (W.BUSY, W.LOST),  # not seen for a lease
    (W.LOST, W.ONLINE), (W.LOST, W.BUSY),  # seen again (its heartbeat or lease)
    (W.ONLINE, W.SIGNED_OFF), (W.BUSY, W.SIGNED_OFF), (W.LOST, W.SIGNED_OFF),
])

PRODUCT_TRANSITIONS: Transitions[ProductStage] = Transitions(
    "watched product", ProductStage, [P.BAKING, P.READY, P.FAILED], [
        (P.BAKING, P.READY),  # the backend finished it
        (P.BAKING, P.BAKING),  # lost by the backend: submitted again
        (P.BAKING, P.FAILED), (P.READY, P.FAILED),  # the bake failed / its result is unusable
        (P.BAKING, P.SUPERSEDED), (P.READY, P.SUPERSEDED),
        (P.READY, P.CHECKED_IN),
    ])

ACTIVE_BAKE_STATES: tuple[BakeState, ...] = (B.QUEUED, B.RUNNING)  # bakes with work to lease
FINAL_BAKE_STATES: tuple[BakeState, ...] = BAKE_TRANSITIONS.final()  # done, failed, cancelled
