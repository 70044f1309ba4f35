"""A site's own height margin (terrain.plausibility): null is the service's HEIGHT_MARGIN_M.

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-25
"""

import sqlalchemy as sa
from alembic import op

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("sites") as batch:
        batch.add_column(sa.Column("height_margin_m", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("sites") as batch:
        batch.drop_column("height_margin_m")
