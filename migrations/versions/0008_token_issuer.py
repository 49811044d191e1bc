"""API tokens: the account that issued each token (through any chain of tokens) and the token
that issued it, so that revoking an account's tokens reaches every token issued with them.

Revision ID: 0008_token_issuer
Revises: 0007_summaries
Create Date: 2026-12-21
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0008_token_issuer'
down_revision = '0007_summaries'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('api_tokens') as batch:
        batch.add_column(sa.Column('issuer_user_id', sa.Integer(), nullable=True))
        batch.add_column(sa.Column('issuer_token_id', sa.Integer(), nullable=True))
    conn = op.get_bind()
    users = {name: uid for uid, name in conn.execute(sa.text("SELECT id, name FROM users"))}
    tokens = list(conn.execute(sa.text("SELECT id, name, created_by FROM api_tokens ORDER BY id")))
    latest: dict[str, tuple[int, int | None]] = {}  # token name -> (id, issuer account) so far
    for tid, name, created_by in tokens:
        parent, account = None, None
        if created_by and created_by.startswith("token:") and created_by[6:] in latest:
            parent, account = latest[created_by[6:]]
        elif created_by in users:
            account = users[created_by]
        if parent is not None or account is not None:
            conn.execute(sa.text("UPDATE api_tokens SET issuer_user_id = :a, issuer_token_id = :p "
                                 "WHERE id = :i"), {"a": account, "p": parent, "i": tid})
        latest[name] = (tid, account)
    op.create_index('ix_api_tokens_issuer_user_id', 'api_tokens', ['issuer_user_id'])


def downgrade() -> None:
    op.drop_index('ix_api_tokens_issuer_user_id', 'api_tokens')
    with op.batch_alter_table('api_tokens') as batch:
        batch.drop_column('issuer_token_id')
        batch.drop_column('issuer_user_id')
