"""The simulated site with its run: ``assembly_runs.sim_world`` keeps the embedded achiever's simulated site
(blocks, arm axes, gripper) as of the run's last completed step, so a restarted process resumes the run on the
same site, placed blocks where they were, not on a fresh one.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-17 17:40:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op


revision: str = '0009'
down_revision: str | None = '0008'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table('assembly_runs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('sim_world', sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('assembly_runs', schema=None) as batch_op:
        batch_op.drop_column('sim_world')
