"""Next-best-view guidance: the precision target of a session and of a robot.

Revision ID: 0006_guidance_target
Revises: 0005_override_reason
Create Date: 2026-12-21
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0006_guidance_target'
down_revision = '0005_override_reason'
branch_labels = None
depends_on = None

TABLES = ('robots', 'calibration_sessions')


def upgrade() -> None:
    for t in TABLES:
        with op.batch_alter_table(t) as batch:
            batch.add_column(sa.Column('target_translation_mm', sa.Float(), nullable=True))
            batch.add_column(sa.Column('target_rotation_deg', sa.Float(), nullable=True))


def downgrade() -> None:
    for t in TABLES:
        with op.batch_alter_table(t) as batch:
            batch.drop_column('target_rotation_deg')
            batch.drop_column('target_translation_mm')
