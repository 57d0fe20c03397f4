"""Throw-away PostgreSQL databases for tests of the distributed mode (server at 127.0.0.1:5432, trust auth)."""

from __future__ import annotations

import asyncio
import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import asyncpg

PG_HOST = os.environ.get("INSITU_TEST_PG_HOST", "127.0.0.1")
PG_PORT = int(os.environ.get("INSITU_TEST_PG_PORT", "5432"))
PG_USER = os.environ.get("INSITU_TEST_PG_USER", "postgres")


async def _admin(sql: str) -> None:
    conn = await asyncpg.connect(host=PG_HOST, port=PG_PORT, user=PG_USER, database="postgres", timeout=3)
    try:
        await conn.execute(sql)
    finally:
        await conn.close()


def postgres_reachable() -> bool:
    try:
        asyncio.run(_admin("SELECT 1"))
        return True
    except (OSError, asyncpg.PostgresError, TimeoutError):
        return False


def database_url(name: str) -> str:
    """The SQLAlchemy URL of the database ``name`` on the test server."""
    return f"postgresql+asyncpg://{PG_USER}@{PG_HOST}:{PG_PORT}/{name}"


def create_database(name: str, template: str | None = None) -> str:
    """A new database ``name``: empty, or a copy of the database ``template`` (nobody may be connected to it);
    its SQLAlchemy URL."""
    asyncio.run(_admin(f'CREATE DATABASE "{name}"' + (f' TEMPLATE "{template}"' if template else "")))
    return database_url(name)


def drop_database(name: str) -> None:
    asyncio.run(_admin(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))


@contextmanager
def scratch_database(template: str | None = None) -> Iterator[str]:
    """A new database for one test (empty, or a copy of ``template``); its SQLAlchemy URL. Dropped afterwards."""
    name = f"insitu_test_{uuid.uuid4().hex[:10]}"
    url = create_database(name, template)
    try:
        yield url
    finally:
        drop_database(name)
