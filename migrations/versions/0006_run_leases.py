"""Run leases: one driver per assembly run. An achiever worker that claims a run writes its name in
``assembly_runs.driver`` and beats ``heartbeat_at`` while it drives; a run left ``running`` is taken over only
once its heartbeat is stale (its worker died), as jobs are.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-17 14:50:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op


revision: str = '0006'
down_revision: str | None = '0005'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table('assembly_runs', schema=None) as batch_op:
        batch_op.add_column(sa.Column('driver', sa.String(length=200), nullable=True))
        batch_op.add_column(sa.Column('heartbeat_at', sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('assembly_runs', schema=None) as batch_op:
        batch_op.drop_column('heartbeat_at')
        batch_op.drop_column('driver')
