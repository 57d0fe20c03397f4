"""Alembic runs forward to head and back to base on SQLite and on PostgreSQL, and matches the models."""

from __future__ import annotations

import asyncio

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect
from sqlalchemy.ext.asyncio import create_async_engine

from app.core.database import SchemaNotMigratedError, alembic_config, ensure_migrated
from app.core.tables import Base
from tests.conftest import require_service
from tests.pg import postgres_reachable, scratch_database

EXPECTED_TABLES = {
    "sites",
    "surveyed_markers",
    "bim_models",
    "checklist_items",
    "cameras",
    "robots",
    "api_tokens",
    "wall_designs",
    "plans",
    "plan_steps",
    "assembly_runs",
    "assembly_step_records",
    "inspection_missions",
    "detections",
    "item_statuses",
    "reports",
    "jobs",
    "estop_events",
}


async def _tables_and_drift(url: str) -> tuple[set[str], list]:
    engine = create_async_engine(url)
    async with engine.connect() as conn:
        tables = await conn.run_sync(lambda c: set(inspect(c).get_table_names()) - {"alembic_version"})
        drift = await conn.run_sync(lambda c: compare_metadata(MigrationContext.configure(c), Base.metadata))
    await engine.dispose()
    return tables, drift


async def _check_migrated(url: str) -> None:
    engine = create_async_engine(url)
    try:
        await ensure_migrated(engine)
    finally:
        await engine.dispose()


def _round_trip(url: str) -> None:
    cfg = alembic_config(url)
    with pytest.raises(SchemaNotMigratedError, match="insitu db upgrade"):
        asyncio.run(_check_migrated(url))
    command.upgrade(cfg, "head")
    tables, drift = asyncio.run(_tables_and_drift(url))
    assert tables >= EXPECTED_TABLES
    assert drift == [], "models and migrations disagree"
    asyncio.run(_check_migrated(url))  # no error once migrated
    command.downgrade(cfg, "base")
    tables, _ = asyncio.run(_tables_and_drift(url))
    assert tables == set()


def test_migrations_round_trip_on_sqlite(tmp_path) -> None:
    _round_trip(f"sqlite+aiosqlite:///{tmp_path / 'm.sqlite3'}")


@pytest.mark.services
def test_migrations_round_trip_on_postgresql() -> None:
    require_service("PostgreSQL at 127.0.0.1:5432", postgres_reachable())
    with scratch_database() as url:
        _round_trip(url)


async def test_app_refuses_to_start_on_an_unmigrated_database(tmp_path) -> None:
    from app.core.settings import Settings
    from app.main import create_app

    app = create_app(Settings(data_dir=tmp_path))
    with pytest.raises(SchemaNotMigratedError, match="run `insitu db upgrade`"):
        async with app.router.lifespan_context(app):
            pass
