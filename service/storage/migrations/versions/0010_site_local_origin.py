"""A site's local origin as a setting (design.georef): null is the default, the grid's
lower-left corner rounded down to whole metres.

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-25
"""

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None

COLUMNS = ("local_origin_x_m", "local_origin_y_m", "local_origin_z_m")


def upgrade() -> None:
    with op.batch_alter_table("sites") as batch:
        for name in COLUMNS:
            batch.add_column(sa.Column(name, sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("sites") as batch:
        for name in reversed(COLUMNS):
            batch.drop_column(name)
