"""The revision pipeline: job leases and causes, the site's fused state on every survey.

jobs: ``cause`` (design, survey, spec), the ``spec`` a spec change revises with, and a lease (``lease_owner``, ``lease_until``) that a
claim commits before the compute starts; state ``running`` while a lease is held.
surveys: the site's fused state after the survey (heights and the survey id that set each
cell), whether it replaces the reference, and the plausibility figures it passed with.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column(
        "jobs", sa.Column("cause", sa.String(16), nullable=False, server_default="survey")
    )
    op.add_column("jobs", sa.Column("lease_owner", sa.String(100), nullable=True))
    op.add_column("jobs", sa.Column("lease_until", sa.DateTime(timezone=True), nullable=True))
    op.add_column("jobs", sa.Column("spec", sa.JSON(), nullable=True))
    op.add_column("surveys", sa.Column("state_zlib", sa.LargeBinary(), nullable=True))
    op.add_column("surveys", sa.Column("state_sha256", sa.String(64), nullable=True))
    op.add_column("surveys", sa.Column("provenance_zlib", sa.LargeBinary(), nullable=True))
    op.add_column("surveys", sa.Column("provenance_sha256", sa.String(64), nullable=True))
    op.add_column(
        "surveys",
        sa.Column("replaces_reference", sa.Boolean(), nullable=False, server_default=sa.false()),
    )
    op.add_column("surveys", sa.Column("overlap_share", sa.Float(), nullable=True))
    op.add_column("surveys", sa.Column("median_abs_dz_m", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("surveys") as batch:
        for name in (
            "median_abs_dz_m",
            "overlap_share",
            "replaces_reference",
            "provenance_sha256",
            "provenance_zlib",
            "state_sha256",
            "state_zlib",
        ):
            batch.drop_column(name)
    with op.batch_alter_table("jobs") as batch:
        for name in ("spec", "lease_until", "lease_owner", "cause"):
            batch.drop_column(name)
