"""The life cycle after the verdict: the signed records of a family case's steps and its physical tests

``case_records``: one signed record per life-cycle step (``app.ta.lifecycle``), chained to the family's
previous record and pointing to its first EC record (``notification_records`` is not changed).
``physical_tests``: the measured NEDC CO2 of a vehicle, with its test report file and that file's SHA-256;
one per vehicle and revision (a correction is the next revision).

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-24 22:10:00
"""

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "case_records",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("family_id", sa.String(length=200), nullable=False),
        sa.Column("sequence", sa.Integer(), nullable=False),
        sa.Column("step", sa.String(length=32), nullable=False),
        sa.Column("state", sa.String(length=32), nullable=False),
        sa.Column("result_id", sa.String(length=36), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("actor_org_id", sa.String(length=36), nullable=False),
        sa.Column("actor_key_id", sa.String(length=32), nullable=False),
        sa.Column("record", sa.JSON(), nullable=False),
        sa.Column("record_sha256", sa.String(length=64), nullable=False),
        sa.Column("previous_sha256", sa.String(length=64), nullable=False),
        sa.ForeignKeyConstraint(["result_id"], ["results.id"]),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("previous_sha256"),
        sa.UniqueConstraint("record_sha256"),
    )
    op.create_index("ux_case_records_family_sequence", "case_records", ["family_id", "sequence"], unique=True)
    op.create_index("ix_case_records_result_id", "case_records", ["result_id"])
    op.create_table(
        "physical_tests",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("family_id", sa.String(length=200), nullable=False),
        sa.Column("vehicle", sa.String(length=1), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("corrects_test_id", sa.String(length=36), nullable=True),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("result_id", sa.String(length=36), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("co2_g_km", sa.Float(), nullable=False),
        sa.Column("udc_g_km", sa.Float(), nullable=False),
        sa.Column("eudc_g_km", sa.Float(), nullable=False),
        sa.Column("laboratory", sa.String(length=200), nullable=False),
        sa.Column("test_reference", sa.String(length=200), nullable=False),
        sa.Column("test_date", sa.String(length=10), nullable=False),
        sa.Column("far_from_prediction_confirmed", sa.Boolean(), nullable=False),
        sa.Column("recorded_by_org_id", sa.String(length=36), nullable=False),
        sa.Column("recorded_by_key_id", sa.String(length=32), nullable=False),
        sa.Column("report_filename", sa.String(length=255), nullable=False),
        sa.Column("report_media_type", sa.String(length=100), nullable=False),
        sa.Column("report_sha256", sa.String(length=64), nullable=False),
        sa.Column("report", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["result_id"], ["results.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index(
        "ux_physical_tests_vehicle_revision",
        "physical_tests",
        ["family_id", "vehicle", "revision"],
        unique=True,
    )
    op.create_index("ix_physical_tests_result_id", "physical_tests", ["result_id"])


def downgrade() -> None:
    op.drop_table("physical_tests")
    op.drop_table("case_records")
