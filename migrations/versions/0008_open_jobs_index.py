"""PostgreSQL: an index of the open jobs only, in the order claims take them

A claim selects the oldest claimable job. Through ``ix_jobs_claimable`` (status, available_at) it read
every open job and sorted them, and also the index entries of the superseded versions of every job
queued since the table's last vacuum, each checked against its table row (920 of them after 1 000
jobs). ``ix_jobs_open`` (available_at, only where the status is queued or running) gives the claim its
first claimable entry in order. SQLite keeps no superseded versions, and its planner keeps to
``ix_jobs_claimable``: it gets no such index.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-18 17:40:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None

OPEN_JOBS = "status IN ('queued', 'running')"  # as app.db.models.OPEN_JOBS when this was written


def upgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.create_index("ix_jobs_open", "jobs", ["available_at"], postgresql_where=sa.text(OPEN_JOBS))


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.drop_index("ix_jobs_open", table_name="jobs")
