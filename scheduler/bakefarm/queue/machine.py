"""The job state machine: ``Farm``, the one class that changes job and bake states.

Job states and the only transitions::

    queued --lease--> leased --result--> done
      ^                 |  \\--failure / rejected upload / lease expiry--> queued (or failed
      |                 |                                                   after max_attempts)
      +---release-------+  (sign-off: back at once, not counted)
    queued | leased --cancel--> cancelled        (the bake is cancelled or has failed)
    queued --supersede--> cancelled              (bakefarm.vcs: a newer commit changed the product;
                                                  leased jobs finish, their results are kept)

Bake states: queued -> running (first lease) -> assembling (every job done) -> done,
or failed (a job failed: its other jobs are cancelled) or cancelled.  A bake that is
not assembled by the farm (synthetic bakes of the benchmark) goes running -> done.

Rules (docs/protocol.md, docs/farm.md):

* A lease lasts ``lease_seconds`` from the last heartbeat.  Expired leases are put
  back by :meth:`Farm.sweep` (the service runs it every ``expiry_check_s``), which
  :meth:`Farm.lease` and :meth:`Farm.heartbeat` also apply first.
* An outage of the scheduler is never charged to a job or worker: on start
  (:meth:`Farm.grace_leases`) and after any gap between sweeps longer than the lease
  (the process was stopped), every live lease is extended to at least now +
  ``lease_seconds``.  A late upload on an expired lease whose job is still queued (not
  leased again) is recorded if it verifies: the job is done once.
* ``failures`` counts failed, rejected and expired attempts; at ``max_attempts`` the
  job fails with the collected messages.  A worker that failed a job or whose upload
  was rejected is never given that job again (``job_exclusions``); one that failed
  ``blocklist_after`` jobs of a bake is kept off that bake (``bake_blocks``).  An
  expired lease excludes nobody: it says the worker stopped, not that it cannot do
  the job.
* A ``bad_input`` failure fails the job and its bake at once with the worker's
  message: inputs are content-addressed, so every worker would fail the same way
  (no retry, no exclusion, no blocklist).
* A queued job that every online worker (not signed off, seen within
  ``lease_seconds``) is excluded from or blocked on fails at once, naming the workers
  and their failures (Flamenco's rule).  With no worker online a bake waits, with the
  message ``waiting: no worker online``.
* Fair share by stride scheduling between entities: an artist (every bake submitted
  with that artist's token, ``submitted_by``) or else a single bake (commit bakes, bakes
  of the shared submit token).  Each lease advances its entity's virtual time ``vpass``
  by ``1 / priority`` -- for an artist, every active bake of theirs moves together -- and
  the next lease goes to the bake with work and the smallest ``vpass`` (ties: higher
  priority, then older).  Artist bakes (default priority 10) so get ten leases for every
  one a commit bake (priority 1) gets: they go ahead, and commit bakes never starve (a
  weight, not a strict order: with n artists busy a commit bake still gets 1 lease in
  10 n + 1).  Two artists interleave lease by lease however many bakes each queued;
  inside one artist their bakes go oldest first.  A new bake starts at its artist's
  ``vpass`` when the artist has active bakes, a commit's bake where that commit's active
  bakes end (so a commit's bakes run one after another: the earlier ones are assembled and
  pushed ahead while the later ones bake, instead of all ending together), else at the
  smallest ``vpass`` of the active bakes, so it neither jumps ahead on old credit nor waits
  for a backlog.
* An artist's new bake of a (zone, time of day, product) with other inputs, region or base
  commit supersedes their own older unfinished one (its queued jobs are cancelled, as
  :meth:`Farm.supersede_bake` does for commits); another artist's bakes are never touched.
  An artist token cancels only the bakes it submitted (:class:`Forbidden`).
* Every method is one database transaction; each returns plain values.  Concurrent
  callers are safe on PostgreSQL (conditional updates, row locks on the bake in
  job-then-bake order) and serialised by ``BEGIN IMMEDIATE`` on SQLite.

The states and their transition tables are :mod:`bakefarm.states`; ``Farm`` is one class put
together from one module per concept: :mod:`.workers`, :mod:`.bakes` (and assembly),
:mod:`.leases`, :mod:`.batches` (several jobs per lease call, several leases per heartbeat),
:mod:`.sweeps` (outages, expiry, no eligible worker), :mod:`.artists` (named
artist tokens) and :mod:`.reads`, over
:mod:`.base` (transactions, events) and :mod:`.sql` (tables, hot-path statements).
"""

from __future__ import annotations

from .artists import ArtistOps
from .bakes import BakeOps, job_doc_hash
from .base import FarmConfig, LeaseGrant, token_hash
from .batches import MAX_BATCH, BatchOps, BeatAnswer
from .errors import Conflict, FarmError, Forbidden, Invalid, NotFound
from .leases import LeaseOps
from .reads import ReadOps
from .sql import ACTIVE_BAKE_STATES, EXCLUDING_OUTCOMES, FAILURE_OUTCOMES, WAITING_NO_WORKER
from .sweeps import SweepOps
from .workers import WorkerOps

__all__ = ["Farm", "FarmConfig", "FarmError", "Conflict", "Forbidden", "NotFound", "Invalid",
           "LeaseGrant", "token_hash", "job_doc_hash", "WAITING_NO_WORKER", "ACTIVE_BAKE_STATES",
           "FAILURE_OUTCOMES", "EXCLUDING_OUTCOMES", "MAX_BATCH", "BeatAnswer"]


class Farm(WorkerOps, ArtistOps, BakeOps, LeaseOps, BatchOps, SweepOps, ReadOps):
    """The queue over one database.  ``on_event(kind, fields)`` sees every transition
    (after commit); ``on_queued()`` is called when jobs became leasable.  Every public method
    is one transaction and returns plain values (see the module's rules)."""
