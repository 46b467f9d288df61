"""PostgreSQL: the large columns (inputs as received, their canonical form, result documents) are
compressed with lz4 instead of pglz

A submission stores two ~450 kB copies of its input and a result a ~330 kB document. PostgreSQL
compresses such values out of line with pglz by default, which took most of a submission's time on the
server (a submission through the service: 78 ms with pglz, 40 ms with lz4, on 2 cores). lz4 compresses
slightly less (the demo input: 284 kB with pglz, 314 kB with lz4). Values already stored keep their
compression; SQLite is unaffected. Servers built without lz4 keep pglz.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 17:10:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

LARGE_COLUMNS = {"submissions": ("raw_input", "canonical_json"), "results": ("document",)}


def upgrade() -> None:
    if _supports_lz4():
        _set_compression("lz4")


def downgrade() -> None:
    if _supports_lz4():
        _set_compression("pglz")


def _supports_lz4() -> bool:
    connection = op.get_bind()
    if connection.dialect.name != "postgresql":
        return False
    allowed = connection.execute(
        sa.text("SELECT enumvals FROM pg_settings WHERE name = 'default_toast_compression'")
    ).scalar()
    return bool(allowed) and "lz4" in allowed


def _set_compression(method: str) -> None:
    for table, columns in LARGE_COLUMNS.items():
        changes = ", ".join(f"ALTER COLUMN {column} SET COMPRESSION {method}" for column in columns)
        op.execute(f"ALTER TABLE {table} {changes}")
