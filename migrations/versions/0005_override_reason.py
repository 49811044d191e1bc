"""Finalisation: the reason given for accepting a result with failing checks.

Revision ID: 0005_override_reason
Revises: 0004_accounts
Create Date: 2026-12-15
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0005_override_reason'
down_revision = '0004_accounts'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('finalisations') as batch:
        batch.add_column(sa.Column('override_reason', sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('finalisations') as batch:
        batch.drop_column('override_reason')
