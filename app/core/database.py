"""The async database: engine, sessions, and the check that the schema is migrated.

SQLite (the embedded default) runs in WAL mode with foreign keys on, so API, workers and readers share one
file; PostgreSQL (the distributed mode) is reached through asyncpg. Alembic owns the schema: the app refuses
to start on a database that is not at the newest migration.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Coroutine
from pathlib import Path
from typing import Annotated, Any, TypeVar

from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from fastapi import Depends, Request
from sqlalchemy import event, make_url, text
from sqlalchemy.engine import Connection
from sqlalchemy.exc import DBAPIError
from sqlalchemy.ext.asyncio import AsyncEngine, AsyncSession, async_sessionmaker, create_async_engine

from app.core.errors import DatabaseUnreachableError, Problem
from app.core.settings import Settings

MIGRATIONS_DIR = Path(__file__).resolve().parents[2] / "migrations"


class SchemaNotMigratedError(RuntimeError):
    """The database is behind the code's migrations."""


def create_engine(settings: Settings) -> AsyncEngine:
    """An engine for the configured URL; SQLite gets WAL, foreign keys and a busy timeout."""
    url = settings.resolved_database_url
    if settings.is_sqlite:
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        # An aiosqlite connection is a thread; one over the pool is opened and closed around each use.
        engine = create_async_engine(url, connect_args={"timeout": 30}, pool_size=10, max_overflow=10)

        @event.listens_for(engine.sync_engine, "connect")
        def _sqlite_pragmas(dbapi_connection, _record) -> None:  # type: ignore[no-untyped-def]
            cursor = dbapi_connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA synchronous=NORMAL")  # WAL stays consistent; no fsync per commit
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute("PRAGMA busy_timeout=30000")
            cursor.close()

        return engine
    engine = create_async_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=10, pool_timeout=5)

    @event.listens_for(engine.sync_engine, "do_connect")
    def _unreachable_on_connect(dialect, _record, cargs, cparams):  # type: ignore[no-untyped-def]
        # The driver raises a bare OSError for a refused or unresolvable server; name it for what it is.
        try:
            return dialect.loaded_dbapi.connect(*cargs, **cparams)
        except OSError as exc:
            raise DatabaseUnreachableError(f"{engine.url.render_as_string(hide_password=True)}: {exc}") from exc

    return engine


POSTGRES_NO_SUCH_DATABASE = "3D000"  # SQLSTATE invalid_catalog_name
POSTGRES_DATABASE_EXISTS = "42P04"  # SQLSTATE duplicate_database


def _sqlstate(exc: BaseException) -> str | None:
    orig = getattr(exc, "orig", None)
    return getattr(orig, "sqlstate", None) or getattr(orig, "pgcode", None)


def is_missing_database(exc: BaseException) -> bool:
    """The server is up but has no database of the URL's name."""
    return isinstance(exc, DBAPIError) and _sqlstate(exc) == POSTGRES_NO_SUCH_DATABASE


async def reach_database(settings: Settings, create_missing: bool = False) -> bool:
    """Connect to the configured database once; with ``create_missing``, a PostgreSQL server that lacks it gets
    it (``CREATE DATABASE``, through the server's ``postgres`` database). True when it was created. Raises
    :class:`DatabaseUnreachableError` when the server cannot be reached, the driver's error when it refuses."""
    engine = create_engine(settings)
    try:
        async with engine.connect():
            return False
    except DBAPIError as exc:
        if settings.is_sqlite or not create_missing or not is_missing_database(exc):
            raise
    finally:
        await engine.dispose()
    url = make_url(settings.resolved_database_url)
    server = create_async_engine(url.set(database="postgres"), isolation_level="AUTOCOMMIT")
    try:
        async with server.connect() as conn:
            await conn.execute(text(f"CREATE DATABASE {server.dialect.identifier_preparer.quote(url.database)}"))
    except DBAPIError as exc:
        if _sqlstate(exc) != POSTGRES_DATABASE_EXISTS:  # another process created it meanwhile
            raise
    finally:
        await server.dispose()
    return True


def alembic_config(database_url: str) -> Config:
    """Alembic configured for this repository's migrations and the given database."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", database_url)
    return cfg


def _current_heads(connection: Connection) -> set[str]:
    return set(MigrationContext.configure(connection).get_current_heads())


async def ensure_migrated(engine: AsyncEngine) -> None:
    """Raise :class:`SchemaNotMigratedError` unless the database is at the newest migration."""
    script = ScriptDirectory.from_config(alembic_config(str(engine.url)))
    expected = set(script.get_heads())
    async with engine.connect() as conn:
        current = await conn.run_sync(_current_heads)
    if current != expected:
        raise SchemaNotMigratedError(
            f"database {engine.url.render_as_string(hide_password=True)} is at revision "
            f"{sorted(current) or 'none'}, the code needs {sorted(expected)}: run `insitu db upgrade`"
        )


ResultT = TypeVar("ResultT")


async def run_to_completion(work: Coroutine[Any, Any, ResultT]) -> ResultT:
    """Run ``work`` in a task of its own to its end, even when the caller is cancelled meanwhile; the
    cancellation is raised to the caller once ``work`` is done."""
    task = asyncio.ensure_future(work)
    cancelled = False
    while True:
        try:
            result = await asyncio.shield(task)
            break
        except asyncio.CancelledError:
            if task.done():
                raise
            cancelled = True
    if cancelled:
        raise asyncio.CancelledError
    return result


class Session(AsyncSession):
    """A session whose commit and close finish even when its task is cancelled (a robot's stream ends while
    its tasks are in a commit): otherwise the pool's reset of the connection, which follows the commit, is
    cancelled halfway, SQLAlchemy logs an error and the connection is lost."""

    async def commit(self) -> None:
        await run_to_completion(super().commit())

    async def close(self) -> None:
        await run_to_completion(super().close())


def create_sessionmaker(engine: AsyncEngine) -> async_sessionmaker[AsyncSession]:
    return async_sessionmaker(engine, class_=Session, expire_on_commit=False)


async def get_session(request: Request) -> AsyncIterator[AsyncSession]:
    """One session per request; the view commits what it means to keep. Closing it after the database went
    away fails (the rollback has no connection): that is swallowed, the request has been answered already."""
    session = request.app.state.sessionmaker()
    try:
        yield session
    finally:
        try:
            await session.close()
        except (DBAPIError, OSError):
            await session.invalidate()


SessionDep = Annotated[AsyncSession, Depends(get_session)]


RowT = TypeVar("RowT")


async def get_or_404(session: AsyncSession, table: type[RowT], row_id: int, noun: str) -> RowT:
    """The row of ``table`` with ``row_id``, or a 404 problem that names the ``noun`` ("no robot 7")."""
    row = await session.get(table, row_id)
    if row is None:
        raise Problem(404, "Not Found", f"no {noun} {row_id}")
    return row
