"""demos.version: incremented on every change of a demo, its frames or masks (response cache, ETag)

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14 19:40:00
"""
from alembic import op
import sqlalchemy as sa


revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None


def upgrade() -> None:
    # Existing rows get version 1 (the server default); the application increments it from then on.
    with op.batch_alter_table('demos', schema=None) as batch_op:
        batch_op.add_column(sa.Column('version', sa.Integer(), server_default='1', nullable=False))


def downgrade() -> None:
    with op.batch_alter_table('demos', schema=None) as batch_op:
        batch_op.drop_column('version')
