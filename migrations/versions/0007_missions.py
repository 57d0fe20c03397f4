"""Inspection missions reference a checklist and are driven like assembly runs: the goal plan, the goals done,
the error, start and end times, and the runner's lease (``driver``, ``heartbeat_at``); the list of item ids
goes, the checklist's items and their ``item_statuses`` rows stand for it.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-17 15:30:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op


revision: str = '0007'
down_revision: str | None = '0006'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table('inspection_missions', schema=None) as batch_op:
        batch_op.add_column(sa.Column('checklist_id', sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column('goal_plan', sa.JSON(), nullable=True))
        batch_op.add_column(sa.Column('goals_done', sa.Integer(), nullable=False, server_default='0'))
        batch_op.add_column(sa.Column('error', sa.String(length=2000), nullable=True))
        batch_op.add_column(sa.Column('started_at', sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column('ended_at', sa.DateTime(timezone=True), nullable=True))
        batch_op.add_column(sa.Column('driver', sa.String(length=200), nullable=True))
        batch_op.add_column(sa.Column('heartbeat_at', sa.DateTime(timezone=True), nullable=True))
        batch_op.create_index(batch_op.f('ix_inspection_missions_checklist_id'), ['checklist_id'], unique=False)
        batch_op.create_foreign_key(
            batch_op.f('fk_inspection_missions_checklist_id_checklists'), 'checklists', ['checklist_id'], ['id'],
            ondelete='SET NULL',
        )
        batch_op.drop_column('checklist_item_ids')
    with op.batch_alter_table('inspection_missions', schema=None) as batch_op:
        batch_op.alter_column('goals_done', server_default=None)


def downgrade() -> None:
    with op.batch_alter_table('inspection_missions', schema=None) as batch_op:
        batch_op.add_column(sa.Column('checklist_item_ids', sa.JSON(), nullable=False, server_default='[]'))
        batch_op.drop_constraint(batch_op.f('fk_inspection_missions_checklist_id_checklists'), type_='foreignkey')
        batch_op.drop_index(batch_op.f('ix_inspection_missions_checklist_id'))
        batch_op.drop_column('heartbeat_at')
        batch_op.drop_column('driver')
        batch_op.drop_column('ended_at')
        batch_op.drop_column('started_at')
        batch_op.drop_column('error')
        batch_op.drop_column('goals_done')
        batch_op.drop_column('goal_plan')
        batch_op.drop_column('checklist_id')
    with op.batch_alter_table('inspection_missions', schema=None) as batch_op:
        batch_op.alter_column('checklist_item_ids', server_default=None)
