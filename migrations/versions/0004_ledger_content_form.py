"""Ledger entries record how their content was written before hashing (``content_form``)

Existing entries hashed their content with ``app.canonical.canonical_json`` (form 1) and keep it, so
they verify exactly as before; new entries use form 2 (``app.canonical.large_canonical_json``), which
writes a result's document in a third of the time (``app.ta.ledger``).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-13 18:40:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("ledger_entries") as table:
        table.add_column(sa.Column("content_form", sa.Integer(), nullable=False, server_default="1"))


def downgrade() -> None:
    # form-2 entries cannot be verified without their form; refuse rather than silently break the chain
    connection = op.get_bind()
    newer = connection.execute(sa.text("SELECT count(*) FROM ledger_entries WHERE content_form <> 1")).scalar()
    if newer:
        raise RuntimeError(f"{newer} ledger entries use content form 2; downgrading would make them unverifiable")
    with op.batch_alter_table("ledger_entries") as table:
        table.drop_column("content_form")
