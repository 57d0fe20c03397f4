"""The emergency stop as a latch: every stop and release of a robot is kept in ``estop_events`` with who
(token id, name and role) and when; the robot is stopped while its latest event is a stop, so a gateway or
API that restarts, or a second gateway, comes up stopped.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-17 17:20:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op


revision: str = '0008'
down_revision: str | None = '0007'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('estop_events',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('robot_id', sa.Integer(), nullable=False),
    sa.Column('action', sa.String(length=10), nullable=False),
    sa.Column('token_id', sa.Integer(), nullable=True),
    sa.Column('token_name', sa.String(length=200), nullable=False),
    sa.Column('role', sa.String(length=20), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['robot_id'], ['robots.id'], name=op.f('fk_estop_events_robot_id_robots'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['token_id'], ['api_tokens.id'], name=op.f('fk_estop_events_token_id_api_tokens'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_estop_events'))
    )
    with op.batch_alter_table('estop_events', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_estop_events_robot_id'), ['robot_id'], unique=False)


def downgrade() -> None:
    with op.batch_alter_table('estop_events', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_estop_events_robot_id'))

    op.drop_table('estop_events')
