"""initial farm schema: workers, bakes, jobs, attempts, exclusions, blocklists

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "workers",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("hostname", sa.String(255), nullable=False),
        sa.Column("version", sa.String(100), nullable=False),
        sa.Column("threads", sa.Integer, nullable=False),
        sa.Column("token_hash", sa.String(64), nullable=False, unique=True),
        sa.Column("registered_at", sa.Float, nullable=False),
        sa.Column("last_seen", sa.Float, nullable=False),
        sa.Column("signed_off", sa.Boolean, nullable=False),
    )
    op.create_table(
        "bakes",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column("seq", sa.Integer, nullable=False, unique=True),
        sa.Column("key", sa.String(64), nullable=False),
        sa.Column("zone", sa.String(64), nullable=False),
        sa.Column("tod", sa.String(64), nullable=True),
        sa.Column("product", sa.String(16), nullable=False),
        sa.Column("quality", sa.String(16), nullable=False),
        sa.Column("samples", sa.Integer, nullable=True),
        sa.Column("source", sa.String(8), nullable=False),
        sa.Column("source_ref", sa.String(200), nullable=False),
        sa.Column("priority", sa.Integer, nullable=False),
        sa.Column("vpass", sa.Float, nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("inputs", sa.Text, nullable=False),
        sa.Column("job_count", sa.Integer, nullable=False),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("started_at", sa.Float, nullable=True),
        sa.Column("finished_at", sa.Float, nullable=True),
        sa.Column("message", sa.Text, nullable=False),
        sa.Column("result", sa.Text, nullable=True),
        sa.Column("assemble", sa.Boolean, nullable=False),
    )
    op.create_index("ix_bakes_key", "bakes", ["key"])
    op.create_index("ix_bakes_state", "bakes", ["state"])
    op.create_table(
        "jobs",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("bake_id", sa.String(32), sa.ForeignKey("bakes.id", ondelete="CASCADE"), nullable=False),
        sa.Column("seq", sa.Integer, nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("product", sa.String(16), nullable=False),
        sa.Column("level", sa.Integer, nullable=False),
        sa.Column("tile_w", sa.Integer, nullable=False),
        sa.Column("tile_h", sa.Integer, nullable=False),
        sa.Column("doc", sa.Text, nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("leases", sa.Integer, nullable=False),
        sa.Column("failures", sa.Integer, nullable=False),
        sa.Column("lease_id", sa.String(32), nullable=True, unique=True),
        sa.Column("worker_id", sa.String(32), nullable=True),
        sa.Column("lease_expiry", sa.Float, nullable=True),
        sa.Column("leased_at", sa.Float, nullable=True),
        sa.Column("progress_done", sa.Integer, nullable=False),
        sa.Column("progress_total", sa.Integer, nullable=False),
        sa.Column("result_sha256", sa.String(64), nullable=True),
        sa.Column("result_size", sa.Integer, nullable=True),
        sa.Column("seconds", sa.Float, nullable=True),
        sa.Column("message", sa.Text, nullable=False),
        sa.UniqueConstraint("bake_id", "name", name="uq_jobs_bake_name"),
    )
    op.create_index("ix_jobs_bake_state_seq", "jobs", ["bake_id", "state", "seq"])
    op.create_index("ix_jobs_state_expiry", "jobs", ["state", "lease_expiry"])
    op.create_table(
        "attempts",
        sa.Column("lease_id", sa.String(32), primary_key=True),
        sa.Column("job_id", sa.Integer, sa.ForeignKey("jobs.id", ondelete="CASCADE"), nullable=False),
        sa.Column("bake_id", sa.String(32), nullable=False),
        sa.Column("worker_id", sa.String(32), nullable=False),
        sa.Column("started_at", sa.Float, nullable=False),
        sa.Column("ended_at", sa.Float, nullable=True),
        sa.Column("outcome", sa.String(16), nullable=True),
        sa.Column("message", sa.Text, nullable=False),
    )
    op.create_index("ix_attempts_job_id", "attempts", ["job_id"])
    op.create_index("ix_attempts_bake_id", "attempts", ["bake_id"])
    op.create_table(
        "job_exclusions",
        sa.Column("job_id", sa.Integer, sa.ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("worker_id", sa.String(32), primary_key=True),
    )
    op.create_table(
        "bake_blocks",
        sa.Column("bake_id", sa.String(32), sa.ForeignKey("bakes.id", ondelete="CASCADE"), primary_key=True),
        sa.Column("worker_id", sa.String(32), primary_key=True),
        sa.Column("created_at", sa.Float, nullable=False),
    )


def downgrade() -> None:
    for t in ("bake_blocks", "job_exclusions", "attempts", "jobs", "bakes", "workers"):
        op.drop_table(t)
