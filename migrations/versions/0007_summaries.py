"""Summaries for lists: a result's figures stored with it, whether a session's inputs are complete,
and the indexes the sessions list filters and counts by.

The figures of existing results are computed here from their documents
(:func:`chaincal.service.figures.figures_of`, which imports no model). ``inputs_complete`` needs
the whole session assembled by the models of the running version, so it is left NULL here and
filled by :func:`chaincal.service.store.summaries.fill_summaries` right after the upgrade
(``chaincal.service.db.migrate`` runs it when it reaches head).

Revision ID: 0007_summaries
Revises: 0006_guidance_target
Create Date: 2026-12-21
"""
from __future__ import annotations

import json

import sqlalchemy as sa
from alembic import op

revision = '0007_summaries'
down_revision = '0006_guidance_target'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('results') as batch:
        batch.add_column(sa.Column('figures', sa.JSON(), nullable=True))
    with op.batch_alter_table('calibration_sessions') as batch:
        batch.add_column(sa.Column('inputs_complete', sa.Boolean(), nullable=True))
        batch.create_index(batch.f('ix_calibration_sessions_created_at'), ['created_at'], unique=False)
    with op.batch_alter_table('shots') as batch:
        batch.create_index(batch.f('ix_shots_evaluation_id'), ['evaluation_id'], unique=False)
    fill_figures(op.get_bind())


def fill_figures(conn) -> None:
    """Compute and store the figures of every result, 200 documents at a time."""
    from chaincal.service.figures import stored_figures

    results = sa.table('results', sa.column('id', sa.Integer), sa.column('document', sa.Text),
                       sa.column('figures', sa.JSON))
    last = 0
    while True:
        rows = conn.execute(sa.select(results.c.id, results.c.document).where(results.c.id > last)
                            .order_by(results.c.id).limit(200)).all()
        if not rows:
            return
        for rid, document in rows:
            try:
                doc = json.loads(document)
            except ValueError:
                doc = None
            conn.execute(results.update().where(results.c.id == rid).values(figures=stored_figures(doc)))
        last = rows[-1][0]


def downgrade() -> None:
    with op.batch_alter_table('shots') as batch:
        batch.drop_index(batch.f('ix_shots_evaluation_id'))
    with op.batch_alter_table('calibration_sessions') as batch:
        batch.drop_index(batch.f('ix_calibration_sessions_created_at'))
        batch.drop_column('inputs_complete')
    with op.batch_alter_table('results') as batch:
        batch.drop_column('figures')
