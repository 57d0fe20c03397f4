"""BIM import: models stored by sha256 with their import job, the components the import found, checklists.

The old ``checklist_items`` table (IFC elements, never written by any code) becomes ``bim_components``;
``checklist_items`` is now what the name says, the items of a ``checklists`` row, and the inspection tables'
``checklist_item_id`` keep referring to it. ``bim_models`` loses ``status``/``error`` (the import job's) and
``file_path`` (the file lies under the data dir by its sha256).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17 14:10:00.000000
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op


revision: str = '0004'
down_revision: str | None = '0003'
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# Foreign keys of the inspection tables to checklist_items: (table, column, ondelete).
INSPECTION_REFERENCES = (('detections', 'checklist_item_id', 'SET NULL'), ('item_statuses', 'checklist_item_id', 'CASCADE'))


def _drop_inspection_references() -> None:
    for table, column, _ in INSPECTION_REFERENCES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.drop_constraint(batch_op.f(f'fk_{table}_{column}_checklist_items'), type_='foreignkey')


def _create_inspection_references() -> None:
    for table, column, ondelete in INSPECTION_REFERENCES:
        with op.batch_alter_table(table, schema=None) as batch_op:
            batch_op.create_foreign_key(
                batch_op.f(f'fk_{table}_{column}_checklist_items'), 'checklist_items', [column], ['id'], ondelete=ondelete
            )


def upgrade() -> None:
    with op.batch_alter_table('bim_models', schema=None) as batch_op:
        batch_op.add_column(sa.Column('size_bytes', sa.BigInteger(), nullable=False, server_default='0'))
        batch_op.add_column(sa.Column('job_id', sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column('imported_at', sa.DateTime(timezone=True), nullable=True))
        batch_op.create_unique_constraint(batch_op.f('uq_bim_models_site_id'), ['site_id', 'sha256'])
        batch_op.create_foreign_key(batch_op.f('fk_bim_models_job_id_jobs'), 'jobs', ['job_id'], ['id'], ondelete='SET NULL')
        batch_op.drop_column('error')
        batch_op.drop_column('file_path')
        batch_op.drop_column('status')
    with op.batch_alter_table('bim_models', schema=None) as batch_op:
        batch_op.alter_column('size_bytes', server_default=None)

    op.create_table('bim_components',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('bim_model_id', sa.Integer(), nullable=False),
    sa.Column('guid', sa.String(length=64), nullable=False),
    sa.Column('ifc_class', sa.String(length=80), nullable=False),
    sa.Column('name', sa.String(length=500), nullable=False),
    sa.Column('type_name', sa.String(length=500), nullable=True),
    sa.Column('storey', sa.String(length=200), nullable=True),
    sa.Column('obb', sa.JSON(), nullable=False),
    sa.Column('footprint', sa.JSON(), nullable=False),
    sa.Column('position', sa.JSON(), nullable=True),
    sa.Column('width_m', sa.Double(), nullable=True),
    sa.Column('height_m', sa.Double(), nullable=True),
    sa.Column('depth_m', sa.Double(), nullable=True),
    sa.Column('normal', sa.JSON(), nullable=True),
    sa.Column('host_guid', sa.String(length=64), nullable=True),
    sa.ForeignKeyConstraint(['bim_model_id'], ['bim_models.id'], name=op.f('fk_bim_components_bim_model_id_bim_models'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_bim_components')),
    sa.UniqueConstraint('bim_model_id', 'guid', name=op.f('uq_bim_components_bim_model_id'))
    )
    op.create_table('checklists',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('site_id', sa.Integer(), nullable=False),
    sa.Column('bim_model_id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['bim_model_id'], ['bim_models.id'], name=op.f('fk_checklists_bim_model_id_bim_models'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['site_id'], ['sites.id'], name=op.f('fk_checklists_site_id_sites'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_checklists'))
    )
    with op.batch_alter_table('checklists', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_checklists_bim_model_id'), ['bim_model_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_checklists_site_id'), ['site_id'], unique=False)

    _drop_inspection_references()
    with op.batch_alter_table('checklist_items', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_checklist_items_bim_model_id'))
    op.drop_table('checklist_items')
    op.create_table('checklist_items',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('checklist_id', sa.Integer(), nullable=False),
    sa.Column('component_id', sa.Integer(), nullable=False),
    sa.Column('inspect_for', sa.JSON(), nullable=False),
    sa.ForeignKeyConstraint(['checklist_id'], ['checklists.id'], name=op.f('fk_checklist_items_checklist_id_checklists'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['component_id'], ['bim_components.id'], name=op.f('fk_checklist_items_component_id_bim_components'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_checklist_items')),
    sa.UniqueConstraint('checklist_id', 'component_id', name=op.f('uq_checklist_items_checklist_id'))
    )
    with op.batch_alter_table('checklist_items', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_checklist_items_component_id'), ['component_id'], unique=False)
    _create_inspection_references()


def downgrade() -> None:
    _drop_inspection_references()
    with op.batch_alter_table('checklist_items', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_checklist_items_component_id'))
    op.drop_table('checklist_items')
    op.create_table('checklist_items',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('bim_model_id', sa.Integer(), nullable=False),
    sa.Column('global_id', sa.String(length=64), nullable=False),
    sa.Column('ifc_class', sa.String(length=80), nullable=False),
    sa.Column('name', sa.String(length=500), nullable=False),
    sa.Column('storey', sa.String(length=200), nullable=True),
    sa.Column('geometry', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['bim_model_id'], ['bim_models.id'], name=op.f('fk_checklist_items_bim_model_id_bim_models'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_checklist_items')),
    sa.UniqueConstraint('bim_model_id', 'global_id', name=op.f('uq_checklist_items_bim_model_id'))
    )
    with op.batch_alter_table('checklist_items', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_checklist_items_bim_model_id'), ['bim_model_id'], unique=False)
    _create_inspection_references()

    with op.batch_alter_table('checklists', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_checklists_site_id'))
        batch_op.drop_index(batch_op.f('ix_checklists_bim_model_id'))
    op.drop_table('checklists')
    op.drop_table('bim_components')

    with op.batch_alter_table('bim_models', schema=None) as batch_op:
        batch_op.add_column(sa.Column('status', sa.String(length=20), nullable=False, server_default='uploaded'))
        batch_op.add_column(sa.Column('file_path', sa.String(length=1000), nullable=False, server_default=''))
        batch_op.add_column(sa.Column('error', sa.String(length=4000), nullable=True))
        batch_op.drop_constraint(batch_op.f('fk_bim_models_job_id_jobs'), type_='foreignkey')
        batch_op.drop_constraint(batch_op.f('uq_bim_models_site_id'), type_='unique')
        batch_op.drop_column('imported_at')
        batch_op.drop_column('job_id')
        batch_op.drop_column('size_bytes')
    with op.batch_alter_table('bim_models', schema=None) as batch_op:
        batch_op.alter_column('status', server_default=None)
        batch_op.alter_column('file_path', server_default=None)
