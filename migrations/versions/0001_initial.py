"""Initial schema: sites, markers, BIM, checklist items, cameras, robots, tokens, designs, plans, runs,
missions, detections, item statuses, reports, jobs.

Revision ID: 0001
Revises: 
Create Date: 2026-12-12 08:08:40.793796
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op


revision: str = '0001'
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table('jobs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('kind', sa.String(length=80), nullable=False),
    sa.Column('status', sa.String(length=20), nullable=False),
    sa.Column('progress', sa.Double(), nullable=False),
    sa.Column('params', sa.JSON(), nullable=False),
    sa.Column('result', sa.JSON(), nullable=True),
    sa.Column('error', sa.String(length=4000), nullable=True),
    sa.Column('attempts', sa.Integer(), nullable=False),
    sa.Column('worker', sa.String(length=200), nullable=True),
    sa.Column('heartbeat_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_jobs'))
    )
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_jobs_kind'), ['kind'], unique=False)
        batch_op.create_index(batch_op.f('ix_jobs_status'), ['status'], unique=False)

    op.create_table('sites',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('description', sa.String(length=2000), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_sites')),
    sa.UniqueConstraint('name', name=op.f('uq_sites_name'))
    )
    op.create_table('bim_models',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('site_id', sa.Integer(), nullable=False),
    sa.Column('filename', sa.String(length=500), nullable=False),
    sa.Column('file_path', sa.String(length=1000), nullable=False),
    sa.Column('sha256', sa.String(length=64), nullable=False),
    sa.Column('ifc_schema', sa.String(length=40), nullable=True),
    sa.Column('status', sa.String(length=20), nullable=False),
    sa.Column('error', sa.String(length=4000), nullable=True),
    sa.Column('summary', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['site_id'], ['sites.id'], name=op.f('fk_bim_models_site_id_sites'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_bim_models'))
    )
    with op.batch_alter_table('bim_models', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_bim_models_site_id'), ['site_id'], unique=False)

    op.create_table('robots',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('site_id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('kind', sa.String(length=10), nullable=False),
    sa.Column('last_seen_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('state', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['site_id'], ['sites.id'], name=op.f('fk_robots_site_id_sites'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_robots')),
    sa.UniqueConstraint('name', name=op.f('uq_robots_name'))
    )
    with op.batch_alter_table('robots', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_robots_site_id'), ['site_id'], unique=False)

    op.create_table('surveyed_markers',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('site_id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('bundle', sa.JSON(), nullable=False),
    sa.Column('T_building_marker', sa.JSON(), nullable=False),
    sa.Column('position_sigma_m', sa.Double(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['site_id'], ['sites.id'], name=op.f('fk_surveyed_markers_site_id_sites'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_surveyed_markers')),
    sa.UniqueConstraint('site_id', 'name', name=op.f('uq_surveyed_markers_site_id'))
    )
    with op.batch_alter_table('surveyed_markers', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_surveyed_markers_site_id'), ['site_id'], unique=False)

    op.create_table('wall_designs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('site_id', sa.Integer(), nullable=True),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('design', sa.JSON(), nullable=False),
    sa.Column('layout', sa.JSON(), nullable=False),
    sa.Column('courses', sa.Integer(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['site_id'], ['sites.id'], name=op.f('fk_wall_designs_site_id_sites'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_wall_designs'))
    )
    with op.batch_alter_table('wall_designs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_wall_designs_site_id'), ['site_id'], unique=False)

    op.create_table('api_tokens',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('role', sa.String(length=20), nullable=False),
    sa.Column('robot_id', sa.Integer(), nullable=True),
    sa.Column('token_sha256', sa.String(length=64), nullable=False),
    sa.Column('revoked_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['robot_id'], ['robots.id'], name=op.f('fk_api_tokens_robot_id_robots'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_api_tokens')),
    sa.UniqueConstraint('token_sha256', name=op.f('uq_api_tokens_token_sha256'))
    )
    op.create_table('cameras',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('robot_id', sa.Integer(), nullable=True),
    sa.Column('width', sa.Integer(), nullable=False),
    sa.Column('height', sa.Integer(), nullable=False),
    sa.Column('K', sa.JSON(), nullable=False),
    sa.Column('dist', sa.JSON(), nullable=False),
    sa.Column('T_base_camera', sa.JSON(), nullable=True),
    sa.Column('intrinsics_report', sa.JSON(), nullable=False),
    sa.Column('extrinsics_report', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['robot_id'], ['robots.id'], name=op.f('fk_cameras_robot_id_robots'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_cameras')),
    sa.UniqueConstraint('name', name=op.f('uq_cameras_name'))
    )
    with op.batch_alter_table('cameras', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_cameras_robot_id'), ['robot_id'], unique=False)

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

    op.create_table('inspection_missions',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('site_id', sa.Integer(), nullable=False),
    sa.Column('bim_model_id', sa.Integer(), nullable=True),
    sa.Column('robot_id', sa.Integer(), nullable=True),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('status', sa.String(length=20), nullable=False),
    sa.Column('checklist_item_ids', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['bim_model_id'], ['bim_models.id'], name=op.f('fk_inspection_missions_bim_model_id_bim_models'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['robot_id'], ['robots.id'], name=op.f('fk_inspection_missions_robot_id_robots'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['site_id'], ['sites.id'], name=op.f('fk_inspection_missions_site_id_sites'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_inspection_missions'))
    )
    with op.batch_alter_table('inspection_missions', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_inspection_missions_site_id'), ['site_id'], unique=False)

    op.create_table('plans',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('wall_design_id', sa.Integer(), nullable=True),
    sa.Column('name', sa.String(length=200), nullable=False),
    sa.Column('source', sa.String(length=20), nullable=False),
    sa.Column('text', sa.Text(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['wall_design_id'], ['wall_designs.id'], name=op.f('fk_plans_wall_design_id_wall_designs'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_plans'))
    )
    op.create_table('assembly_runs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('plan_id', sa.Integer(), nullable=False),
    sa.Column('robot_id', sa.Integer(), nullable=True),
    sa.Column('status', sa.String(length=20), nullable=False),
    sa.Column('last_completed_step', sa.Integer(), nullable=False),
    sa.Column('error', sa.String(length=4000), nullable=True),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['plan_id'], ['plans.id'], name=op.f('fk_assembly_runs_plan_id_plans'), ondelete='RESTRICT'),
    sa.ForeignKeyConstraint(['robot_id'], ['robots.id'], name=op.f('fk_assembly_runs_robot_id_robots'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_assembly_runs'))
    )
    with op.batch_alter_table('assembly_runs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_assembly_runs_plan_id'), ['plan_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_assembly_runs_robot_id'), ['robot_id'], unique=False)

    op.create_table('detections',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('mission_id', sa.Integer(), nullable=True),
    sa.Column('robot_id', sa.Integer(), nullable=True),
    sa.Column('checklist_item_id', sa.Integer(), nullable=True),
    sa.Column('frame_seq', sa.Integer(), nullable=False),
    sa.Column('class_name', sa.String(length=80), nullable=False),
    sa.Column('confidence', sa.Double(), nullable=False),
    sa.Column('box_px', sa.JSON(), nullable=False),
    sa.Column('position_building_m', sa.JSON(), nullable=True),
    sa.Column('dedupe_key', sa.String(length=200), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['checklist_item_id'], ['checklist_items.id'], name=op.f('fk_detections_checklist_item_id_checklist_items'), ondelete='SET NULL'),
    sa.ForeignKeyConstraint(['mission_id'], ['inspection_missions.id'], name=op.f('fk_detections_mission_id_inspection_missions'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['robot_id'], ['robots.id'], name=op.f('fk_detections_robot_id_robots'), ondelete='SET NULL'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_detections')),
    sa.UniqueConstraint('dedupe_key', name=op.f('uq_detections_dedupe_key'))
    )
    with op.batch_alter_table('detections', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_detections_mission_id'), ['mission_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_detections_robot_id'), ['robot_id'], unique=False)

    op.create_table('item_statuses',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('mission_id', sa.Integer(), nullable=False),
    sa.Column('checklist_item_id', sa.Integer(), nullable=False),
    sa.Column('status', sa.String(length=20), nullable=False),
    sa.Column('evidence', sa.JSON(), nullable=False),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['checklist_item_id'], ['checklist_items.id'], name=op.f('fk_item_statuses_checklist_item_id_checklist_items'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['mission_id'], ['inspection_missions.id'], name=op.f('fk_item_statuses_mission_id_inspection_missions'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_item_statuses')),
    sa.UniqueConstraint('mission_id', 'checklist_item_id', name=op.f('uq_item_statuses_mission_id'))
    )
    op.create_table('plan_steps',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('plan_id', sa.Integer(), nullable=False),
    sa.Column('index', sa.Integer(), nullable=False),
    sa.Column('line', sa.Integer(), nullable=False),
    sa.Column('kind', sa.String(length=10), nullable=False),
    sa.Column('frame', sa.String(length=100), nullable=True),
    sa.Column('values', sa.JSON(), nullable=False),
    sa.ForeignKeyConstraint(['plan_id'], ['plans.id'], name=op.f('fk_plan_steps_plan_id_plans'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_plan_steps')),
    sa.UniqueConstraint('plan_id', 'index', name=op.f('uq_plan_steps_plan_id'))
    )
    with op.batch_alter_table('plan_steps', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_plan_steps_plan_id'), ['plan_id'], unique=False)

    op.create_table('reports',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('mission_id', sa.Integer(), nullable=False),
    sa.Column('body', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['mission_id'], ['inspection_missions.id'], name=op.f('fk_reports_mission_id_inspection_missions'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_reports'))
    )
    with op.batch_alter_table('reports', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_reports_mission_id'), ['mission_id'], unique=False)

    op.create_table('assembly_step_records',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('step_index', sa.Integer(), nullable=False),
    sa.Column('command', sa.JSON(), nullable=False),
    sa.Column('poses_used', sa.JSON(), nullable=False),
    sa.Column('completed_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['assembly_runs.id'], name=op.f('fk_assembly_step_records_run_id_assembly_runs'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_assembly_step_records')),
    sa.UniqueConstraint('run_id', 'step_index', name=op.f('uq_assembly_step_records_run_id'))
    )
    with op.batch_alter_table('assembly_step_records', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_assembly_step_records_run_id'), ['run_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('assembly_step_records', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_assembly_step_records_run_id'))

    op.drop_table('assembly_step_records')
    with op.batch_alter_table('reports', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_reports_mission_id'))

    op.drop_table('reports')
    with op.batch_alter_table('plan_steps', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_plan_steps_plan_id'))

    op.drop_table('plan_steps')
    op.drop_table('item_statuses')
    with op.batch_alter_table('detections', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_detections_robot_id'))
        batch_op.drop_index(batch_op.f('ix_detections_mission_id'))

    op.drop_table('detections')
    with op.batch_alter_table('assembly_runs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_assembly_runs_robot_id'))
        batch_op.drop_index(batch_op.f('ix_assembly_runs_plan_id'))

    op.drop_table('assembly_runs')
    op.drop_table('plans')
    with op.batch_alter_table('inspection_missions', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_inspection_missions_site_id'))

    op.drop_table('inspection_missions')
    with op.batch_alter_table('checklist_items', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_checklist_items_bim_model_id'))

    op.drop_table('checklist_items')
    with op.batch_alter_table('cameras', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_cameras_robot_id'))

    op.drop_table('cameras')
    op.drop_table('api_tokens')
    with op.batch_alter_table('wall_designs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_wall_designs_site_id'))

    op.drop_table('wall_designs')
    with op.batch_alter_table('surveyed_markers', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_surveyed_markers_site_id'))

    op.drop_table('surveyed_markers')
    with op.batch_alter_table('robots', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_robots_site_id'))

    op.drop_table('robots')
    with op.batch_alter_table('bim_models', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_bim_models_site_id'))

    op.drop_table('bim_models')
    op.drop_table('sites')
    with op.batch_alter_table('jobs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_jobs_status'))
        batch_op.drop_index(batch_op.f('ix_jobs_kind'))

    op.drop_table('jobs')
