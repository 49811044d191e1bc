"""Robots: what the cell knows of its tilts, the floor's tilt sigma and the IMU's roll/pitch sigma
[deg] (None: the adjustment's defaults).

Revision ID: 0010_robot_tilt_sigmas
Revises: 0009_result_inputs_digest
Create Date: 2026-12-22
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0010_robot_tilt_sigmas'
down_revision = '0009_result_inputs_digest'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('robots') as batch:
        batch.add_column(sa.Column('floor_tilt_sigma_deg', sa.Float(), nullable=True))
        batch.add_column(sa.Column('imu_tilt_sigma_deg', sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('robots') as batch:
        batch.drop_column('imu_tilt_sigma_deg')
        batch.drop_column('floor_tilt_sigma_deg')
