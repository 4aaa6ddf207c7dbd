"""The farm's durable state (SQLAlchemy 2 declarative models).

Only :mod:`bakefarm.queue.machine` changes ``Job.state`` and ``Bake.state``;
everything else reads.  The schema is created and upgraded by the numbered
Alembic migrations in ``migrations/versions`` (never by ``create_all``), and a
test checks that the migrations and these models agree.

Times are UNIX seconds (float, server clock): leases compare them with
``time.time()`` on the one scheduler process.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any

from sqlalchemy import Boolean, Float, ForeignKey, Index, Integer, String, Text, UniqueConstraint
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

from ..states import AttemptOutcome, BakeState, JobState

__all__ = ["Base", "Worker", "Bake", "Job", "Attempt", "JobExclusion", "BakeBlock", "StateColumn",
           "JOB_STATES", "BAKE_STATES"]

JOB_STATES = tuple(JobState)
BAKE_STATES = tuple(BakeState)


class StateColumn(TypeDecorator):
    """A state stored as its enum's value in a VARCHAR(16) (the schema of migration 0001):
    a value that is no member of the enum is refused on the way in (ValueError), and rows read
    through SQLAlchemy come back as enum members."""

    impl = String(16)
    cache_ok = True

    def __init__(self, enum: type[StrEnum]):
        super().__init__()
        self.enum = enum

    def process_bind_param(self, value: Any, dialect) -> str | None:
        return None if value is None else self.enum(value).value

    def process_result_value(self, value: Any, dialect) -> StrEnum | None:
        return None if value is None else self.enum(value)


class Base(DeclarativeBase):
    pass


class Worker(Base):
    __tablename__ = "workers"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    hostname: Mapped[str] = mapped_column(String(255))
    version: Mapped[str] = mapped_column(String(100))
    threads: Mapped[int] = mapped_column(Integer)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    registered_at: Mapped[float] = mapped_column(Float)
    last_seen: Mapped[float] = mapped_column(Float)
    signed_off: Mapped[bool] = mapped_column(Boolean, default=False)


class Bake(Base):
    """(zone, time of day or none, product, source, priority): owns slice jobs."""

    __tablename__ = "bakes"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    seq: Mapped[int] = mapped_column(Integer, unique=True)  # creation order
    key: Mapped[str] = mapped_column(String(64), index=True)  # inputs + settings hash (dedupe)
    zone: Mapped[str] = mapped_column(String(64))
    tod: Mapped[str | None] = mapped_column(String(64), nullable=True)
    product: Mapped[str] = mapped_column(String(16))
    quality: Mapped[str] = mapped_column(String(16))
    samples: Mapped[int | None] = mapped_column(Integer, nullable=True)  # override
    source: Mapped[str] = mapped_column(String(8))  # "commit" | "artist"
    source_ref: Mapped[str] = mapped_column(String(200), default="")
    priority: Mapped[int] = mapped_column(Integer)  # fair-share weight, >= 1
    vpass: Mapped[float] = mapped_column(Float, default=0.0)  # stride scheduling virtual time
    state: Mapped[BakeState] = mapped_column(StateColumn(BakeState), index=True)
    inputs: Mapped[str] = mapped_column(Text, default="[]")  # JSON [{path, sha256, size}]
    job_count: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[float] = mapped_column(Float)
    started_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    finished_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    message: Mapped[str] = mapped_column(Text, default="")
    result: Mapped[str | None] = mapped_column(Text, nullable=True)  # JSON: outputs and hashes
    assemble: Mapped[bool] = mapped_column(Boolean, default=True)  # False: synthetic (bench)
    # the artist token's name; None for commit bakes and the shared submit token
    submitted_by: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)
    region: Mapped[str | None] = mapped_column(Text, nullable=True)  # JSON [x0, z0, x1, z1] (m); None: whole zone
    base_commit: Mapped[str | None] = mapped_column(String(64), nullable=True)  # a region bake composites onto it


class Job(Base):
    __tablename__ = "jobs"
    __table_args__ = (
        UniqueConstraint("bake_id", "name", name="uq_jobs_bake_name"),
        Index("ix_jobs_bake_state_seq", "bake_id", "state", "seq"),
        Index("ix_jobs_state_expiry", "state", "lease_expiry"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    bake_id: Mapped[str] = mapped_column(ForeignKey("bakes.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(Integer)  # order inside the bake
    name: Mapped[str] = mapped_column(String(200))  # the job document's job_id
    product: Mapped[str] = mapped_column(String(16))
    level: Mapped[int] = mapped_column(Integer)
    tile_w: Mapped[int] = mapped_column(Integer)
    tile_h: Mapped[int] = mapped_column(Integer)
    doc: Mapped[str] = mapped_column(Text)  # the protocol job document (JSON)
    state: Mapped[JobState] = mapped_column(StateColumn(JobState))
    leases: Mapped[int] = mapped_column(Integer, default=0)  # times leased
    failures: Mapped[int] = mapped_column(Integer, default=0)  # failed/expired/rejected attempts
    lease_id: Mapped[str | None] = mapped_column(String(32), nullable=True, unique=True)
    worker_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    lease_expiry: Mapped[float | None] = mapped_column(Float, nullable=True)
    leased_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    progress_done: Mapped[int] = mapped_column(Integer, default=0)
    progress_total: Mapped[int] = mapped_column(Integer, default=0)
    result_sha256: Mapped[str | None] = mapped_column(String(64), nullable=True)
    result_size: Mapped[int | None] = mapped_column(Integer, nullable=True)
    seconds: Mapped[float | None] = mapped_column(Float, nullable=True)
    message: Mapped[str] = mapped_column(Text, default="")


class Attempt(Base):
    """One lease of a job: who, when, how it ended (the job's history and failure messages)."""

    __tablename__ = "attempts"

    lease_id: Mapped[str] = mapped_column(String(32), primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    bake_id: Mapped[str] = mapped_column(String(32), index=True)
    worker_id: Mapped[str] = mapped_column(String(32))
    started_at: Mapped[float] = mapped_column(Float)
    ended_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    # None while running (bakefarm.states.AttemptOutcome)
    outcome: Mapped[AttemptOutcome | None] = mapped_column(StateColumn(AttemptOutcome), nullable=True)
    message: Mapped[str] = mapped_column(Text, default="")


class ArtistToken(Base):
    """A named artist's credential: submit and cancel their own bakes, read the farm."""

    __tablename__ = "artist_tokens"

    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)  # sha256 hex of the token
    created_at: Mapped[float] = mapped_column(Float)
    revoked_at: Mapped[float | None] = mapped_column(Float, nullable=True)


class JobExclusion(Base):
    """A worker that failed a job (or let its lease expire) never gets that job again."""

    __tablename__ = "job_exclusions"

    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    worker_id: Mapped[str] = mapped_column(String(32), primary_key=True)


class BakeBlock(Base):
    """A worker that failed ``blocklist_after`` jobs of a bake is kept off that bake."""

    __tablename__ = "bake_blocks"

    bake_id: Mapped[str] = mapped_column(ForeignKey("bakes.id", ondelete="CASCADE"), primary_key=True)
    worker_id: Mapped[str] = mapped_column(String(32), primary_key=True)
    created_at: Mapped[float] = mapped_column(Float)
