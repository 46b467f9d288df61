"""access control and audit: organisations, API keys, tenancy columns, access log, ledger, audit facts

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13 13:20:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "organisations",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("name"),
    )
    op.create_table(
        "manufacturer_wmis",
        sa.Column("wmi", sa.String(length=8), nullable=False),
        sa.Column("organisation_id", sa.String(length=36), nullable=False),
        sa.ForeignKeyConstraint(["organisation_id"], ["organisations.id"]),
        sa.PrimaryKeyConstraint("wmi"),
    )
    with op.batch_alter_table("manufacturer_wmis", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_manufacturer_wmis_organisation_id"), ["organisation_id"], unique=False)
    op.create_table(
        "oversight",
        sa.Column("authority_id", sa.String(length=36), nullable=False),
        sa.Column("manufacturer_id", sa.String(length=36), nullable=False),
        sa.ForeignKeyConstraint(["authority_id"], ["organisations.id"]),
        sa.ForeignKeyConstraint(["manufacturer_id"], ["organisations.id"]),
        sa.PrimaryKeyConstraint("authority_id", "manufacturer_id"),
    )
    op.create_table(
        "api_keys",
        sa.Column("key_id", sa.String(length=32), nullable=False),
        sa.Column("key_sha256", sa.String(length=64), nullable=False),
        sa.Column("organisation_id", sa.String(length=36), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("label", sa.String(length=200), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("revoked_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["organisation_id"], ["organisations.id"]),
        sa.PrimaryKeyConstraint("key_id"),
        sa.UniqueConstraint("key_sha256"),
    )
    with op.batch_alter_table("api_keys", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_api_keys_organisation_id"), ["organisation_id"], unique=False)
    op.create_table(
        "access_log",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("key_id", sa.String(length=32), nullable=False),
        sa.Column("organisation_id", sa.String(length=36), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("action", sa.String(length=16), nullable=False),
        sa.Column("object_kind", sa.String(length=32), nullable=False),
        sa.Column("object_id", sa.String(length=36), nullable=True),
        sa.Column("detail", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("access_log", schema=None) as batch_op:
        batch_op.create_index("ix_access_log_at", ["at"], unique=False)
    op.create_table(
        "ledger_entries",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("sequence", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("object_id", sa.String(length=36), nullable=False),
        sa.Column("content_sha256", sa.String(length=64), nullable=False),
        sa.Column("corrects_entry_id", sa.String(length=36), nullable=True),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("previous_entry_sha256", sa.String(length=64), nullable=True),
        sa.Column("entry_sha256", sa.String(length=64), nullable=False),
        sa.Column("key_id", sa.String(length=16), nullable=False),
        sa.Column("signature", sa.String(length=128), nullable=False),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("entry_sha256"),
        sa.UniqueConstraint("previous_entry_sha256"),
        sa.UniqueConstraint("sequence"),
    )
    with op.batch_alter_table("ledger_entries", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_ledger_entries_object_id"), ["object_id"], unique=False)
    op.create_table(
        "audit_facts",
        sa.Column("result_id", sa.String(length=36), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("mode", sa.String(length=16), nullable=False),
        sa.Column("family_id", sa.String(length=200), nullable=True),
        sa.Column("manufacturer_org_id", sa.String(length=36), nullable=True),
        sa.Column("fuel_type", sa.String(length=32), nullable=True),
        sa.Column("gearbox_type", sa.String(length=16), nullable=True),
        sa.Column("model_version", sa.String(length=64), nullable=True),
        sa.Column("verdict", sa.String(length=32), nullable=False),
        sa.Column("sampled", sa.Boolean(), nullable=True),
        sa.Column("nedc_h_declared_g_km", sa.Float(), nullable=True),
        sa.Column("nedc_h_predicted_g_km", sa.Float(), nullable=True),
        sa.Column("nedc_h_deviation_pct", sa.Float(), nullable=True),
        sa.Column("nedc_l_declared_g_km", sa.Float(), nullable=True),
        sa.Column("nedc_l_predicted_g_km", sa.Float(), nullable=True),
        sa.Column("nedc_l_deviation_pct", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(["result_id"], ["results.id"]),
        sa.PrimaryKeyConstraint("result_id"),
    )
    with op.batch_alter_table("audit_facts", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_audit_facts_created_at"), ["created_at"], unique=False)
        batch_op.create_index(batch_op.f("ix_audit_facts_manufacturer_org_id"), ["manufacturer_org_id"], unique=False)
    with op.batch_alter_table("submissions", schema=None) as batch_op:
        batch_op.add_column(sa.Column("manufacturer_org_id", sa.String(length=36), nullable=True))
        batch_op.add_column(sa.Column("submitted_by_org_id", sa.String(length=36), nullable=True))
        batch_op.add_column(sa.Column("submitted_by_key_id", sa.String(length=32), nullable=True))
        batch_op.create_index(batch_op.f("ix_submissions_manufacturer_org_id"), ["manufacturer_org_id"], unique=False)
        batch_op.create_foreign_key(
            "fk_submissions_manufacturer_org_id", "organisations", ["manufacturer_org_id"], ["id"]
        )
        batch_op.create_foreign_key(
            "fk_submissions_submitted_by_org_id", "organisations", ["submitted_by_org_id"], ["id"]
        )


def downgrade() -> None:
    with op.batch_alter_table("submissions", schema=None) as batch_op:
        batch_op.drop_constraint("fk_submissions_submitted_by_org_id", type_="foreignkey")
        batch_op.drop_constraint("fk_submissions_manufacturer_org_id", type_="foreignkey")
        batch_op.drop_index(batch_op.f("ix_submissions_manufacturer_org_id"))
        batch_op.drop_column("submitted_by_key_id")
        batch_op.drop_column("submitted_by_org_id")
        batch_op.drop_column("manufacturer_org_id")
    op.drop_table("audit_facts")
    op.drop_table("ledger_entries")
    op.drop_table("access_log")
    op.drop_table("api_keys")
    op.drop_table("oversight")
    op.drop_table("manufacturer_wmis")
    op.drop_table("organisations")
