"""The submission rate limit's token buckets live in the database

One row per API key (``app.security.take_submission_token``), so that every API process of a
deployment enforces one limit and a restart does not refill it.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-13 18:50:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "submission_buckets",
        sa.Column("key_id", sa.String(length=32), nullable=False),
        sa.Column("tokens", sa.Float(), nullable=False),
        sa.Column("refilled_at_s", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("key_id"),
    )


def downgrade() -> None:
    op.drop_table("submission_buckets")
