"""Frame results: what the pose and detection workers computed per robot frame, stored exactly once.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-12 08:17:27.471321
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op


revision: str = '0002'
down_revision: str | None = '0001'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('frame_results',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('robot_id', sa.Integer(), nullable=False),
    sa.Column('frame_seq', sa.Integer(), nullable=False),
    sa.Column('kind', sa.String(length=20), nullable=False),
    sa.Column('captured_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('body', sa.JSON(), nullable=False),
    sa.Column('frame_path', sa.String(length=1000), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['robot_id'], ['robots.id'], name=op.f('fk_frame_results_robot_id_robots'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_frame_results')),
    sa.UniqueConstraint('robot_id', 'frame_seq', 'kind', name=op.f('uq_frame_results_robot_id'))
    )
    with op.batch_alter_table('frame_results', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_frame_results_robot_id'), ['robot_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('frame_results', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_frame_results_robot_id'))

    op.drop_table('frame_results')
