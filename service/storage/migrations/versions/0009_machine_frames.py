"""A machine's tf frame and whether its messages hold local or CRS coordinates.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-25
"""

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("machines") as batch:
        batch.add_column(
            sa.Column("frame_id", sa.String(200), nullable=False, server_default="map")
        )
        batch.add_column(
            sa.Column("coordinates", sa.String(8), nullable=False, server_default="local")
        )


def downgrade() -> None:
    with op.batch_alter_table("machines") as batch:
        batch.drop_column("coordinates")
        batch.drop_column("frame_id")
