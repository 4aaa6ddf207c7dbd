"""Scheduler settings: environment (``BAKEFARM_*``) or keyword arguments, validated once at start."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from bakefarm.zones import MAX_JOBS_PER_BAKE

__all__ = ["Settings", "DatabaseSettings"]


class DatabaseSettings(BaseSettings):
    """Where the scheduler's database is: the same fields, flags and environment as
    :class:`Settings` without the secrets, for the admin commands run on the scheduler host
    (``bakefarm artist``) against the database ``bakefarm serve`` uses."""

    model_config = SettingsConfigDict(env_prefix="BAKEFARM_", extra="ignore", frozen=True)

    data_dir: Path = Field(Path("farm"), description="scheduler state: database, blobs, results, zones")
    db_url: str | None = Field(None, description="SQLAlchemy URL or SQLite file (default: DATA_DIR/bakefarm.db)")

    @property
    def database_url(self) -> str:
        return self.db_url or str((self.data_dir / "bakefarm.db").absolute())


class Settings(DatabaseSettings):
    """Everything the scheduler needs.  ``bakefarm serve`` fills these from its flags and the
    environment; a bad value stops the server before it listens, naming the setting."""

    model_config = SettingsConfigDict(env_prefix="BAKEFARM_", extra="forbid", frozen=True)

    store: str | None = Field(None, description="blob store: a folder, file:///folder or s3://bucket/prefix "
                                                "(default: DATA_DIR/blobs)")
    results_dir: Path | None = Field(None, description="assembled bakes (default: DATA_DIR/results)")
    worker_token: SecretStr = Field(..., description="shared secret workers register with")
    submit_token: SecretStr = Field(..., description="secret of submitters (CLI, artists, webhooks)")
    viewer_token: SecretStr | None = Field(None, description="read-only secret of the dashboard and other viewers: "
                                                             "reads only, the event stream included")
    lease_seconds: float = Field(30.0, gt=0, le=3600)
    heartbeat_interval_s: float = Field(5.0, gt=0, le=600)
    max_attempts: int = Field(3, ge=1, le=100)
    blocklist_after: int = Field(3, ge=1, le=1000)
    max_wait_s: float = Field(60.0, gt=0, le=60)
    artist_priority: int = Field(10, ge=1, le=1_000_000)
    commit_priority: int = Field(1, ge=1, le=1_000_000)
    max_result_bytes: int = Field(256 << 20, ge=1024, description="largest result upload (bytes)")
    max_blob_bytes: int = Field(2 << 30, ge=1024, description="largest blob upload (bytes): streamed to a "
                                                              "temporary file in the store, never held in memory")
    max_jobs_per_bake: int = Field(MAX_JOBS_PER_BAKE, ge=1, le=10_000_000,
                                   description="most jobs one submission may create (zone.toml [bake] tile_size "
                                               "and resolution decide the count); checked before planning")
    assembly_retry_s: float = Field(5.0, gt=0, le=3600, description="first wait before an assembly that met a "
                                                                    "full or read-only disk is retried (doubles)")
    assembly_retry_max_s: float = Field(300.0, gt=0, le=86400, description="longest wait between such retries")
    health_probe_s: float = Field(2.0, ge=0, le=600, description="how long /health reuses a store probe")
    expiry_check_s: float = Field(1.0, gt=0, le=60, description="period of the lease expiry task")
    log_level: str = Field("INFO")
    public_url: str | None = Field(None, description="URL shown to users (default: from the request)")

    @field_validator("worker_token", "submit_token", "viewer_token")
    @classmethod
    def _long_enough(cls, v: SecretStr | None) -> SecretStr | None:
        if v is not None and len(v.get_secret_value()) < 8:
            raise ValueError("must be at least 8 characters")
        return v

    @field_validator("log_level")
    @classmethod
    def _level(cls, v: str) -> str:
        v = v.upper()
        if v not in ("DEBUG", "INFO", "WARNING", "ERROR"):
            raise ValueError("must be DEBUG, INFO, WARNING or ERROR")
        return v

    @model_validator(mode="after")
    def _distinct(self) -> Settings:
        if self.worker_token.get_secret_value() == self.submit_token.get_secret_value():
            raise ValueError("worker_token and submit_token must differ")
        if self.viewer_token is not None and self.viewer_token.get_secret_value() in (
                self.worker_token.get_secret_value(), self.submit_token.get_secret_value()):
            raise ValueError("viewer_token must differ from worker_token and submit_token")
        if self.heartbeat_interval_s >= self.lease_seconds:
            raise ValueError("heartbeat_interval_s must be shorter than lease_seconds")
        return self

    # resolved paths (database_url: DatabaseSettings) ------------------------------
    @property
    def store_spec(self) -> str:
        return self.store or str((self.data_dir / "blobs").absolute())

    @property
    def results_path(self) -> Path:
        return (self.results_dir or self.data_dir / "results").absolute()

    @property
    def zones_path(self) -> Path:
        return (self.data_dir / "zones").absolute()
