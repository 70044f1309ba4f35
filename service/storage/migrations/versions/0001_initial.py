"""The initial schema: tokens, sites, surveys, designs, revisions, jobs, events, idempotency keys.

Revision ID: 0001
Revises:
Create Date: 2026-12-13
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
TS = sa.DateTime(timezone=True)


def _id() -> sa.Column:
    return sa.Column("id", ID, primary_key=True, autoincrement=True)


def upgrade() -> None:
    op.create_table(
        "tokens",
        _id(),
        sa.Column("token_sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("role", sa.String(16), nullable=False),
        sa.Column("sites", sa.JSON(), nullable=False),
        sa.Column("label", sa.String(200), nullable=False),
        sa.Column("revoked", sa.Boolean(), nullable=False),
        sa.Column("created_at", TS, nullable=False),
    )
    op.create_table(
        "sites",
        _id(),
        sa.Column("name", sa.String(64), nullable=False, unique=True),
        sa.Column("origin_x_m", sa.Float(), nullable=False),
        sa.Column("origin_y_m", sa.Float(), nullable=False),
        sa.Column("resolution_m", sa.Float(), nullable=False),
        sa.Column("rows", sa.Integer(), nullable=False),
        sa.Column("cols", sa.Integer(), nullable=False),
        sa.Column("crs", sa.Text(), nullable=True),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("created_at", TS, nullable=False),
    )
    op.create_table(
        "surveys",
        _id(),
        sa.Column("site_id", ID, sa.ForeignKey("sites.id"), nullable=False, index=True),
        sa.Column("source", sa.String(16), nullable=False),
        sa.Column("taken_at", TS, nullable=False),
        sa.Column("created_at", TS, nullable=False),
        sa.Column("input_format", sa.String(16), nullable=False),
        sa.Column("reprojected_from", sa.Text(), nullable=True),
        sa.Column("valid_share", sa.Float(), nullable=False),
        sa.Column("z_zlib", sa.LargeBinary(), nullable=False),
        sa.Column("z_sha256", sa.String(64), nullable=False),
    )
    op.create_table(
        "designs",
        _id(),
        sa.Column("site_id", ID, sa.ForeignKey("sites.id"), nullable=False, index=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("original_survey_id", ID, sa.ForeignKey("surveys.id"), nullable=True),
        sa.Column("last_number", sa.Integer(), nullable=False),
        sa.Column("created_at", TS, nullable=False),
    )
    op.create_table(
        "revisions",
        _id(),
        sa.Column("design_id", ID, sa.ForeignKey("designs.id"), nullable=False, index=True),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("cause", sa.String(16), nullable=False),
        sa.Column("survey_id", ID, sa.ForeignKey("surveys.id"), nullable=True),
        sa.Column("created_at", TS, nullable=False),
        sa.Column("desired_zlib", sa.LargeBinary(), nullable=False),
        sa.Column("desired_sha256", sa.String(64), nullable=False),
        sa.Column("part_zlib", sa.LargeBinary(), nullable=False),
        sa.Column("part_sha256", sa.String(64), nullable=False),
        sa.Column("design_line", sa.JSON(), nullable=False),
        sa.Column("volumes", sa.JSON(), nullable=False),
        sa.Column("free_parameter", sa.String(100), nullable=False),
        sa.Column("free_value", sa.Float(), nullable=False),
        sa.Column("balanced", sa.Boolean(), nullable=False),
        sa.Column("imbalance_m3", sa.Float(), nullable=False),
        sa.Column("mean_error_m", sa.Float(), nullable=True),
        sa.Column("moved_share", sa.Float(), nullable=True),
        sa.UniqueConstraint("design_id", "number", name="uq_revisions_design_number"),
    )
    op.create_table(
        "jobs",
        _id(),
        sa.Column("site_id", ID, sa.ForeignKey("sites.id"), nullable=False),
        sa.Column("design_id", ID, sa.ForeignKey("designs.id"), nullable=False, index=True),
        sa.Column("survey_id", ID, sa.ForeignKey("surveys.id"), nullable=False),
        sa.Column("state", sa.String(16), nullable=False, index=True),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("created_at", TS, nullable=False),
        sa.Column("finished_at", TS, nullable=True),
    )
    op.create_table(
        "events",
        _id(),
        sa.Column("site_id", ID, sa.ForeignKey("sites.id"), nullable=False, index=True),
        sa.Column("kind", sa.String(32), nullable=False),
        sa.Column("payload", sa.JSON(), nullable=False),
        sa.Column("created_at", TS, nullable=False),
    )
    op.create_table(
        "idempotency_keys",
        _id(),
        sa.Column("site_id", ID, sa.ForeignKey("sites.id"), nullable=False),
        sa.Column("key", sa.String(200), nullable=False),
        sa.Column("request_sha256", sa.String(64), nullable=False),
        sa.Column("survey_id", ID, sa.ForeignKey("surveys.id"), nullable=False),
        sa.Column("created_at", TS, nullable=False),
        sa.UniqueConstraint("site_id", "key", name="uq_idempotency_site_key"),
    )


def downgrade() -> None:
    for table in (
        "idempotency_keys",
        "events",
        "jobs",
        "revisions",
        "designs",
        "surveys",
        "sites",
        "tokens",
    ):
        op.drop_table(table)
