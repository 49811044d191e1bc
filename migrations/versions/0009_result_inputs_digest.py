"""Results: a digest of the inputs they were computed from (finalising a result of other inputs
is refused, and the wizard says the result is stale).

Revision ID: 0009_result_inputs_digest
Revises: 0008_token_issuer
Create Date: 2026-12-21
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0009_result_inputs_digest'
down_revision = '0008_token_issuer'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('results') as batch:
        batch.add_column(sa.Column('inputs_digest', sa.String(64), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('results') as batch:
        batch.drop_column('inputs_digest')
