"""A succeeded job records how long its model computation took

``jobs.model_seconds``: wall time of the correlation in the worker (the attempt that succeeded), apart
from claiming, reading the input and writing the result. Jobs finished before stay NULL.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-13 22:20:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("model_seconds", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("model_seconds")
