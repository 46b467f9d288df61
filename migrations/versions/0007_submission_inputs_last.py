"""SQLite: a submission's two input copies are stored at the end of its row, its canonical form first

SQLite stores a row's columns in table order and a large value in a chain of overflow pages. Reading
a column stored after a 450 kB input walks that chain (about 110 pages per copy): a submission looked
up without its inputs (every result write, result and job view) took 0.6-0.7 ms instead of 0.3, and
the worker's read of the canonical form walked the raw copy first. Each input column is re-added at
the end (SQLite adds columns only there and needs a default for NOT NULL), filled, and the old one
dropped. PostgreSQL keeps large values out of line (TOAST): it is left as it is.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-14 02:10:00
"""

from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

INPUT_COLUMNS = ("canonical_json", "raw_input")  # in their new order: the worker reads the first alone


def upgrade() -> None:
    if op.get_bind().dialect.name != "sqlite":
        return
    for column in INPUT_COLUMNS:
        op.execute(f"ALTER TABLE submissions ADD COLUMN {column}_moved BLOB NOT NULL DEFAULT x''")
        op.execute(f"UPDATE submissions SET {column}_moved = {column}")
        op.execute(f"ALTER TABLE submissions DROP COLUMN {column}")
        op.execute(f"ALTER TABLE submissions RENAME COLUMN {column}_moved TO {column}")


def downgrade() -> None:
    """Nothing to undo: the columns' order carries no meaning, only their speed."""
