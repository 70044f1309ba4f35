"""Machines of a site (ROS namespace, ROS version, assigned design) and the surveys each sent.

Revision ID: 0004
Revises: 0005
Create Date: 2026-12-16
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0005"
branch_labels = None
depends_on = None

ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
TS = sa.DateTime(timezone=True)


def upgrade() -> None:
    op.create_table(
        "machines",
        sa.Column("id", ID, primary_key=True, autoincrement=True),
        sa.Column("site_id", ID, sa.ForeignKey("sites.id"), nullable=False, index=True),
        sa.Column("name", sa.String(64), nullable=False),
        sa.Column("ros_namespace", sa.String(200), nullable=False),
        sa.Column("ros_version", sa.Integer(), nullable=False),
        sa.Column("design_id", ID, sa.ForeignKey("designs.id"), nullable=False),
        sa.Column("created_at", TS, nullable=False),
        sa.UniqueConstraint("site_id", "name", name="uq_machines_site_name"),
        sa.UniqueConstraint("ros_namespace", name="uq_machines_ros_namespace"),
    )
    op.create_table(
        "machine_surveys",
        sa.Column("survey_id", ID, sa.ForeignKey("surveys.id"), primary_key=True),
        sa.Column("machine_id", ID, sa.ForeignKey("machines.id"), nullable=False, index=True),
    )


def downgrade() -> None:
    op.drop_table("machine_surveys")
    op.drop_table("machines")
