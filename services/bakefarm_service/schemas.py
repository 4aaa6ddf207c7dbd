"""Request and response bodies (pydantic): ``*Create`` in, ``*Public`` out, one family per thing."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StringConstraints,
    TypeAdapter,
    ValidationInfo,
    field_validator,
)

from bakefarm.queue.batches import MAX_BATCH
from bakefarm.states import AttemptOutcome, BakeState, JobState, WorkerState

Sha256 = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{64}$")]
Commit = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{40}$")]  # a git commit id (SHA-1, lowercase)
Name = Annotated[str, StringConstraints(pattern=r"^[a-z0-9][a-z0-9_-]{0,63}$")]
Product = Literal["irradiance", "ao", "height"]
Quality = Literal["preview", "final"]
_PART = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]{0,127}$")
# Counters stored in the database's 32-bit INTEGER columns (rows of a tile)
Count = Annotated[int, Field(ge=0, le=(1 << 31) - 1)]


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class FieldError(BaseModel):
    """One reason a request did not match the schema (pydantic's error, location first)."""

    loc: list[str | int] = Field(description="where: body, query, path or header, then the field path")
    msg: str
    type: str = Field(description="pydantic's error type, e.g. missing, string_too_long")


class Problem(BaseModel):
    """Every error answer of the farm: an RFC 9457 problem (content type
    ``application/problem+json``).  ``detail`` is always one human-readable string; ``field``
    names the input at fault when there is one."""

    type: str = Field("about:blank", description="RFC 9457: about:blank, the status code says it all")
    title: str = Field(description="the status code's phrase, e.g. Conflict")
    status: int = Field(ge=400, le=599)
    detail: str = Field(description="what went wrong, for a person")
    field: str | None = Field(None, description="the request field (or file) at fault, dotted")
    check: str | None = Field(None, description="uploadResult 422: the rule the result failed (docs/job-format.md)")
    errors: list[FieldError] | None = Field(None, description="422 for a request the schema refuses: every reason")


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
    blocklisted_bakes: list[str] = Field(default_factory=list, description=(
        "bakes this worker is kept off: it failed blocklist_after of their jobs (bake ids, oldest first)"))
    excluded_jobs: list[str] = Field(default_factory=list, description=(
        "jobs still queued or leased that this worker failed or let expire, so never gets again "
        "(job ids, at most 50)"))


# --------------------------------------------------------------------------- leases
# --------------------------------------------------------------------------- the job document
# What a worker leases: docs/job-format.md, with the zone's inputs named by content hash (the
# worker fetches them from /blobs).  baker-worker/src/bake/job.cpp and worker/blob_cache.cpp read
# it; baker-worker/tests/fixtures/jobs/ holds documents generated from this schema in
# services/openapi.yaml (tests/farm/job_fixtures.py) that the worker's reader is tested on.
def _never_null(schema: dict[str, Any]) -> None:
    """An optional key that, when present, has its type (the worker reads absent and null
    differently): drop the ``null`` branch and the ``default: null`` pydantic writes."""
    schema.pop("default", None)
    branches = schema.pop("anyOf", None)
    if branches:
        (kept,) = [b for b in branches if b.get("type") != "null"]
        schema.update(kept)


def _optional(description: str = "", **kw: Any) -> Any:
    return Field(None, description=description or None, json_schema_extra=_never_null, **kw)


class _Doc(BaseModel):
    model_config = ConfigDict(extra="forbid")


Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Colour = Annotated[list[Annotated[float, Field(ge=0)]], Field(min_length=3, max_length=3,
                                                              description="RGB, not negative")]
JobProduct = Literal["irradiance", "ao", "height"]


class FileRef(_Doc):
    name: str = Field(min_length=1, max_length=255, examples=["city.bin"],
                      description="a plain file name, unique among the zone's files (laid out in one folder)")
    sha256: Sha256 = Field(examples=["0" * 64])


class GeometryRef(FileRef):
    name: str = Field(min_length=1, max_length=255, examples=["city.gltf"],
                      description="a plain file name, unique among the zone's files (laid out in one folder)")
    sha256: Sha256 = Field(examples=["2" * 64])
    resources: list[FileRef] | None = _optional("files the geometry references (glTF buffers and images, "
                                                "OBJ material libraries), relative to it")


class ZoneBounds(_Doc):
    x0: float = Field(examples=[-8.0])
    z0: float = Field(examples=[-8.0])
    x1: float = Field(examples=[8.0], description="more than x0")
    z1: float = Field(examples=[8.0], description="more than z0")


class JobZone(_Doc):
    name: str = Field(min_length=1, examples=["plaza"])
    bounds: ZoneBounds = Field(description="metres, world x/z (y up)")
    resolution: int = Field(ge=1, le=16384, description="texels a side at level 0 (a power of two)", examples=[16])
    levels: list[float] = Field(min_length=1, description="heights of the levels, strictly increasing; at most "
                                "log2(resolution) + 1 of them", examples=[[1.0, 3.0]])
    geometry: list[GeometryRef]


class Sun(_Doc):
    direction: Vec3 = Field(description="unit vector towards the sun", examples=[[0.0, 0.8, -0.6]])
    irradiance: Colour = Field(description="RGB W/m^2", examples=[[800.0, 780.0, 750.0]])
    angular_radius: float = Field(ge=0, le=0.5, description="radians", examples=[0.0047])


class SkyConstant(_Doc):
    type: Literal["constant"]
    radiance: Colour = Field(examples=[[0.4, 0.5, 0.6]])


class SkyGradient(_Doc):
    type: Literal["gradient"]
    zenith: Colour = Field(examples=[[0.2, 0.3, 0.6]])
    horizon: Colour = Field(examples=[[0.6, 0.7, 0.8]])
    ground: Colour = Field(examples=[[0.1, 0.1, 0.1]])


class SkyEnvmap(_Doc):
    type: Literal["envmap"]
    name: str = Field(min_length=1, max_length=255, description="the sky map's file name", examples=["sky.exr"])
    sha256: Sha256 = Field(examples=["1" * 64])
    scale: float = Field(ge=0, examples=[1.0])
    rotation: float = Field(description="radians about +y", examples=[0.0])


Sky = Annotated[SkyConstant | SkyGradient | SkyEnvmap, Field(discriminator="type")]


class PointLight(_Doc):
    position: Vec3 = Field(examples=[[0.0, 2.0, 0.0]])
    intensity: Colour = Field(description="RGB W/sr", examples=[[10.0, 10.0, 10.0]])


class SpotLight(_Doc):
    position: Vec3 = Field(examples=[[0.0, 4.0, 0.0]])
    direction: Vec3 = Field(description="not zero", examples=[[0.0, -1.0, 0.0]])
    intensity: Colour = Field(description="RGB W/sr", examples=[[50.0, 50.0, 50.0]])
    cos_outer: float = Field(ge=-1, le=1, examples=[0.76])
    cos_inner: float = Field(ge=-1, le=1, description="cos_outer..1", examples=[0.86])


class JobLighting(_Doc):
    sun: Sun | None = _optional()
    sky: Sky
    point_lights: list[PointLight]
    spot_lights: list[SpotLight]


class JobTile(_Doc):
    x: int = Field(ge=0, examples=[0])
    y: int = Field(ge=0, examples=[0])
    width: int = Field(ge=1, examples=[8])
    height: int = Field(ge=1, examples=[8])


class JobSettings(_Doc):
    """The bake settings; the keys after ``ao_radius`` are the estimator's (docs/job-format.md):
    absent, the job bakes with the plain path tracer."""

    max_bounces: int = Field(ge=1, le=1024, examples=[4])
    include_direct: bool = Field(examples=[False])
    ao_radius: float = Field(gt=0, examples=[5.0])
    estimator: Literal["path", "cache", "guided"] | None = _optional("default path")
    target_rel_error: float | None = _optional("default 0: no adaptive sampling", ge=0, le=1, examples=[0.05])
    min_samples: int | None = _optional("adaptive: the first check", ge=1, le=1 << 20, examples=[2])
    check_steps: int | None = _optional(
        "default 1: adaptive: convergence checks per doubling of the samples (2: 512, 768, 1024, 1536)",
        ge=1, le=8, examples=[1],
    )
    error_batches: int | None = _optional(
        "default 8: independently scrambled batches whose spread is the stated error (1: sqrt(var / n))",
        ge=1, le=64, examples=[8],
    )
    validity: Literal["paired", "two_sided", "w_only"] | None = _optional("default paired: the sample rule")
    max_backface_fraction: float | None = _optional(
        "default 1 (off): a texel whose sample directions first meet a back face in more than this share is inside",
        ge=0, le=1, examples=[1.0],
    )
    min_valid_fraction: float | None = _optional(
        "default 0.05: adaptive: a texel confidently below this valid fraction is declared invalid",
        ge=0, le=1, examples=[0.05],
    )
    area_average: bool | None = _optional("default true", examples=[True])
    skip_emissive: bool | None = _optional("default false", examples=[False])
    sample_emitters: bool | None = _optional(
        "default true: next-event estimation of emissive triangles and envmap skies", examples=[True]
    )
    lights_by_contribution: bool | None = _optional(
        "default false: a path vertex picks its local light by its contribution there, not by power", examples=[False]
    )
    light_connections: bool | None = _optional(
        "default false: each sample also connects p to where light from a local light or an emitter first lands (MIS)",
        examples=[False],
    )
    connected_vertices: int | None = _optional(
        "default 0: with light_connections, where that light lands is also connected to the path's first N hits (MIS)",
        ge=0, le=4, examples=[0],
    )
    emitters_by_contribution: bool | None = _optional(
        "default false: a path vertex picks an emissive triangle by its cluster's power over distance squared",
        examples=[False],
    )
    sampler: Literal["sobol", "random"] | None = _optional("default sobol")
    cache_cell: float | None = _optional("metres; default the level-0 texel size", ge=0, examples=[0.5])
    cache_angle: float | None = _optional("default 0.1", ge=0, le=1, examples=[0.1])
    cache_samples: int | None = _optional("default 16", ge=1, le=1 << 16, examples=[4])


class _Job(_Doc):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    schema_: Literal["bakefarm.job/1"] = Field(alias="schema")
    job_id: str = Field(min_length=1, max_length=300, examples=["plaza-noon-irradiance-L0-T0_0"])
    zone: JobZone
    lighting: JobLighting | None = _optional("the irradiance product's only")
    product: JobProduct
    level: int = Field(ge=0, examples=[0])
    tile: JobTile = Field(description="a rectangle of the level, whose size is resolution >> level")
    samples: int = Field(ge=1, le=1 << 20, examples=[4])
    seed: int = Field(ge=0, examples=[1])
    settings: JobSettings


class IrradianceJob(_Job):
    """An irradiance job: it needs the lighting."""

    lighting: JobLighting
    product: Literal["irradiance"]


class AoJob(_Job):
    product: Literal["ao"]


class HeightJob(_Job):
    product: Literal["height"]
    level: Literal[0] = Field(description="height jobs are level 0")


JobDocument = Annotated[IrradianceJob | AoJob | HeightJob, Field(discriminator="product")]
"""One job: everything the baker needs, inputs by content hash (docs/job-format.md)."""
JOB_DOCUMENT: TypeAdapter[IrradianceJob | AoJob | HeightJob] = TypeAdapter(JobDocument)


class LeasedJob(BaseModel):
    """One job of a batch lease, with its own lease (heartbeated, uploaded, lost on its own)."""

    lease_id: str
    lease_expiry: str = Field(description="ISO 8601 UTC")
    job: JobDocument


class LeasePublic(LeasedJob):
    more: list[LeasedJob] | None = _optional(
        "leaseJob with max_jobs > 1: the batch's other jobs (possibly none), each with its own lease; "
        "absent when max_jobs is 1")


class HeartbeatCreate(_In):
    done: Count
    total: Count


class HeartbeatPublic(BaseModel):
    action: Literal["continue", "abort"]
    lease_expiry: str | None = None


LeaseIdText = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{32}$")]


class LeaseBeat(_In):
    lease_id: LeaseIdText
    done: Count
    total: Count


class HeartbeatBatchCreate(_In):
    leases: list[LeaseBeat] = Field(min_length=1, max_length=MAX_BATCH,
                                    description=f"the leases to extend (1..{MAX_BATCH})")


class LeaseBeatPublic(BaseModel):
    """One lease's answer: status 200 with its action, or the status the single heartbeat would
    answer for it (403 another worker's, 404 unknown, 409 no longer held: drop that job)."""

    lease_id: str
    status: Literal[200, 403, 404, 409]
    action: Literal["continue", "abort"] | None = None
    lease_expiry: str | None = None
    detail: str | None = None


class HeartbeatBatchPublic(BaseModel):
    leases: list[LeaseBeatPublic] = Field(description="one answer per lease asked, in the same order")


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
    region: list[float] | None = Field(
        None, min_length=4, max_length=4,
        description="x0, z0, x1, z1 in world metres (x0 < x1, z0 < z1): bake only the tiles a lookup in this "
                    "rectangle can touch and composite them onto base_commit's checked-in texture; "
                    "null: the whole zone")
    # validate_default: the check that region needs it runs when base_commit is absent too, so the
    # 422 names base_commit (region is declared first: it is in info.data when valid)
    base_commit: Commit | None = Field(None, validate_default=True,
                                       description="the commit whose checked-in bake a region bake composites "
                                                   "onto (40 lowercase hex; required with region)")

    @field_validator("region")
    @classmethod
    def _region(cls, v: list[float] | None) -> list[float] | None:
        if v is None:
            return v
        if not all(math.isfinite(c) for c in v):
            raise ValueError("x0, z0, x1, z1 must be finite numbers")
        x0, z0, x1, z1 = v
        if not (x0 < x1 and z0 < z1):
            raise ValueError(f"needs x0 < x1 and z0 < z1, got {x0:g}, {z0:g}, {x1:g}, {z1:g}")
        return v

    @field_validator("base_commit")
    @classmethod
    def _base_for_region(cls, v: str | None, info: ValidationInfo) -> str | None:
        if v is None and info.data.get("region") is not None:
            raise ValueError("required when region is given (the commit whose checked-in bake the region "
                             "is composited onto)")
        return v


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
    submitted_by: str | None = Field(None, description="the artist token's name; null for commit bakes "
                                                       "and bakes of the shared submit token")
    region: list[float] | None = Field(None, description="x0, z0, x1, z1 (m) of a region bake; null: whole zone")
    base_commit: str | None = Field(None, description="the commit a region bake composites onto")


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


# --------------------------------------------------------------------------- the repository watcher
class WebhookPublic(BaseModel):
    triggered: bool = Field(description="a fetch of the watched repository was started")
    provider: str | None = _optional("github, gitea or gitlab")
    ignored: str | None = _optional("why a verified delivery triggered nothing")
    after: str | None = Field(None, description="the pushed commit (triggered deliveries)")


class VcsStatus(BaseModel):
    """The watcher's state (docs/vcs.md): its own records, passed through."""

    repo: str
    branch: str
    last_commit: str | None
    fetches: int
    products: dict[str, Any]
    groups: dict[str, Any]
    checkins: list[dict[str, Any]] = Field(description="the last 20")
    failures: list[dict[str, Any]] = Field(description="the last 20")
    events: list[dict[str, Any]] = Field(description="the last 50")
