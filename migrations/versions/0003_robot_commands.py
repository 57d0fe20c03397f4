"""Robot commands: kept until the robot acknowledges them or they expire, so an offline robot gets them later.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-12 10:45:58.636945
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op


revision: str = '0003'
down_revision: str | None = '0002'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('robot_commands',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('robot_id', sa.Integer(), nullable=False),
    sa.Column('body', sa.JSON(), nullable=False),
    sa.Column('status', sa.String(length=10), nullable=False),
    sa.Column('expires_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('sent_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('acked_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['robot_id'], ['robots.id'], name=op.f('fk_robot_commands_robot_id_robots'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_robot_commands'))
    )
    with op.batch_alter_table('robot_commands', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_robot_commands_robot_id'), ['robot_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('robot_commands', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_robot_commands_robot_id'))

    op.drop_table('robot_commands')
