"""Request and response bodies (pydantic): ``*Create`` in, ``*Public`` out, one family per thing."""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StringConstraints, field_validator

from bakefarm.states import AttemptOutcome, BakeState, JobState, WorkerState

Sha256 = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{64}$")]
Name = Annotated[str, StringConstraints(pattern=r"^[a-z0-9][a-z0-9_-]{0,63}$")]
Product = Literal["irradiance", "ao", "height"]
Quality = Literal["preview", "final"]
_PART = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]{0,127}$")
# Counters stored in the database's 32-bit INTEGER columns (rows of a tile)
Count = Annotated[int, Field(ge=0, le=(1 << 31) - 1)]


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Problem(BaseModel):
    """Every error the farm raises itself: what went wrong and which field."""

    detail: str
    field: str | None = None


# --------------------------------------------------------------------------- workers
class WorkerCreate(_In):
    name: str = Field(min_length=1, max_length=200)
    hostname: str = Field(min_length=1, max_length=255)
    version: str = Field(min_length=1, max_length=100)
    threads: int = Field(ge=1, le=4096)


class WorkerSession(BaseModel):
    worker_id: str
    session_token: str
    heartbeat_interval_s: float
    lease_seconds: float


class WorkerPublic(BaseModel):
    worker_id: str
    name: str
    hostname: str
    version: str
    threads: int
    registered_at: str
    last_seen: str
    state: WorkerState = Field(
        description="lost: not seen for more than lease_seconds (its lease would have expired)")
    online: bool = Field(description="state is online or busy")
    signed_off: bool
    job_id: str | None = None


# --------------------------------------------------------------------------- leases
class LeasePublic(BaseModel):
    lease_id: str
    lease_expiry: str = Field(description="ISO 8601 UTC")
    job: dict[str, Any] = Field(description="the job document (docs/job-format.md, inputs by sha256)")


class HeartbeatCreate(_In):
    done: Count
    total: Count


class HeartbeatPublic(BaseModel):
    action: Literal["continue", "abort"]
    lease_expiry: str | None = None


class FailureCreate(_In):
    message: str = Field(max_length=20000)
    bad_input: StrictBool = Field(False, description="the job's inputs are bad: it fails at once, not retried")


class FailurePublic(BaseModel):
    state: JobState


class ResultPublic(BaseModel):
    sha256: Sha256


# --------------------------------------------------------------------------- blobs
class BlobPublic(BaseModel):
    sha256: Sha256
    size: int


class BlobQuery(_In):
    sha256: list[Sha256] = Field(max_length=100000)


class BlobMissing(BaseModel):
    missing: list[Sha256]


# --------------------------------------------------------------------------- bakes
class InputFile(_In):
    path: str = Field(min_length=1, max_length=1000,
                      description="relative POSIX path inside the zone folder (no '..', no absolute paths)")
    sha256: Sha256

    @field_validator("path")
    @classmethod
    def _relative(cls, v: str) -> str:
        parts = v.split("/")
        for p in parts:
            if not _PART.fullmatch(p) or p in (".", ".."):
                raise ValueError("must be a relative path of plain names (letters, digits, . _ -), "
                                 f"got {v[:200]!r}")
        return v


class BakeCreate(_In):
    zone: Name
    tod: Name | None = Field(None, description="time of day; required for irradiance, ignored otherwise")
    product: Product
    quality: Quality = "preview"
    samples: int | None = Field(None, ge=1, le=1 << 20, description="override the quality's samples")
    source: Literal["commit", "artist"] = "artist"
    source_ref: str = Field("", max_length=200, description="commit id, or who submitted")
    priority: int | None = Field(None, ge=1, le=1_000_000,
                                 description="fair-share weight (default: artist 10, commit 1)")
    files: list[InputFile] = Field(min_length=1, max_length=10000)
    force: StrictBool = Field(False, description="bake again even if identical inputs were baked")


class Progress(BaseModel):
    queued: int = 0
    leased: int = 0
    done: int = 0
    failed: int = 0
    cancelled: int = 0
    fraction: float = 0.0


class Output(BaseModel):
    path: str
    sha256: Sha256
    size: int


class BakePublic(BaseModel):
    bake_id: str
    zone: str
    tod: str | None
    product: Product
    quality: str
    samples: int | None
    source: Literal["commit", "artist"]
    source_ref: str
    priority: int
    state: BakeState
    jobs: int
    progress: Progress
    created_at: str
    started_at: str | None
    finished_at: str | None
    message: str
    deduplicated: bool = False
    result_dir: str | None = None


class JobPublic(BaseModel):
    job_id: str
    product: Product
    level: int
    width: int
    height: int
    state: JobState
    leases: int
    failures: int
    worker_id: str | None
    done: int
    total: int
    result_sha256: str | None
    seconds: float | None
    message: str


class AttemptPublic(BaseModel):
    lease_id: str
    job_id: str
    worker_id: str
    started_at: str
    ended_at: str | None
    outcome: AttemptOutcome | None
    message: str


class BakeDetail(BakePublic):
    jobs_detail: list[JobPublic]
    attempts: list[AttemptPublic]
    outputs: list[Output]


class Health(BaseModel):
    status: Literal["ok"]
    version: str
    database: str
    store: str
    schema_revision: str
