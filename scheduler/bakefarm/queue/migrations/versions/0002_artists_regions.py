"""artists and region bakes: named artist tokens; who submitted a bake, its region and base commit

Revision ID: 0002
Revises: 0001
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "artist_tokens",
        sa.Column("name", sa.String(64), primary_key=True),
        sa.Column("token_hash", sa.String(64), nullable=False, unique=True),
        sa.Column("created_at", sa.Float, nullable=False),
        sa.Column("revoked_at", sa.Float, nullable=True),
    )
    with op.batch_alter_table("bakes") as batch:
        batch.add_column(sa.Column("submitted_by", sa.String(64), nullable=True))
        batch.add_column(sa.Column("region", sa.Text, nullable=True))
        batch.add_column(sa.Column("base_commit", sa.String(64), nullable=True))
    op.create_index("ix_bakes_submitted_by", "bakes", ["submitted_by"])


def downgrade() -> None:
    op.drop_index("ix_bakes_submitted_by", "bakes")
    with op.batch_alter_table("bakes") as batch:
        for c in ("base_commit", "region", "submitted_by"):
            batch.drop_column(c)
    op.drop_table("artist_tokens")
