"""A running insitu for stream tests, in either mode: settings, seeded robots and tokens, a loopback server.

``embedded``: SQLite (WAL) and the in-process broker and frame bus. ``distributed``: a scratch PostgreSQL
database and Redis (db 15, a key prefix of its own per test), both real; absent services skip the test
(or fail it under INSITU_REQUIRE_SERVICES=1).
"""

from __future__ import annotations

import atexit
import uuid
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager, contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import redis
from alembic import command
from sqlalchemy import select

from app.auth.service import create_token
from app.core.context import ServiceContext
from app.core.database import alembic_config
from app.core.server_thread import ServerThread
from app.core.settings import Settings
from app.main import create_app
from app.robots.models import FrameResult, Robot
from app.sites.models import Site
from app.streaming.frame_bus import create_frame_bus
from app.vision.camera import Camera
from app.vision.models import CameraRecord
from tests.conftest import REDIS_URL, require_service
from tests.pg import create_database, drop_database, postgres_reachable, scratch_database

CAMERA = Camera.from_intrinsics(1000.0, 1000.0, 640.0, 480.0, 1280, 960)
MODES = ["embedded", "distributed"]


def redis_reachable(url: str = REDIS_URL) -> bool:
    try:
        return bool(redis.Redis.from_url(url, socket_connect_timeout=1).ping())
    except (redis.RedisError, OSError):
        return False


def drop_keys(url: str, prefix: str) -> None:
    client = redis.Redis.from_url(url)
    keys = list(client.scan_iter(match=f"{prefix}*", count=500))
    if keys:
        client.delete(*keys)
    client.close()


@cache
def migrated_postgres() -> str:
    """A PostgreSQL database migrated to head once per test process, which each distributed deployment's
    database copies (``CREATE DATABASE ... TEMPLATE``: a tenth of a second, against a second for the
    migrations; tests/test_migrations.py runs them); dropped when the process ends."""
    name = f"insitu_template_{uuid.uuid4().hex[:10]}"
    url = create_database(name)
    atexit.register(drop_database, name)
    command.upgrade(alembic_config(url), "head")
    return name


@contextmanager
def mode_settings(mode: str, tmp_path: Path, sqlite_template: Path, **overrides: Any) -> Iterator[Settings]:
    """Settings of a fresh, migrated deployment in ``mode``; its databases and keys are dropped afterwards."""
    if mode == "embedded":
        (tmp_path / "insitu.sqlite3").write_bytes(sqlite_template.read_bytes())
        yield Settings(data_dir=tmp_path, database_url="", broker_url="memory://", **overrides)
        return
    require_service("PostgreSQL", postgres_reachable())
    require_service("Redis", redis_reachable())
    prefix = f"insitu-test:{uuid.uuid4().hex[:8]}:"
    with scratch_database(template=migrated_postgres()) as url:
        try:
            yield Settings(data_dir=tmp_path, database_url=url, broker_url=REDIS_URL, key_prefix=prefix, **overrides)
        finally:
            drop_keys(REDIS_URL, prefix)


@dataclass
class Seeded:
    site_id: int
    robot_ids: list[int]  # the first streams with its camera in the hello, the second has one registered
    robot_tokens: list[str]
    viewer: str
    admin: str


async def seed(settings: Settings) -> Seeded:
    """A site, two robots (the second with a registered camera), a token for each robot, a viewer, an admin."""
    ctx = ServiceContext.open(settings, create_frame_bus)
    try:
        async with ctx.sessionmaker() as session:
            site = Site(name="stream site")
            session.add(site)
            await session.flush()
            robots = [Robot(site_id=site.id, name=f"scout-{i}", kind="scout") for i in (1, 2)]
            session.add_all(robots)
            await session.flush()
            session.add(
                CameraRecord(name="scout-2-front", robot_id=robots[1].id, T_base_camera=None, **CAMERA.to_json())
            )
            tokens = [(await create_token(session, "robot", robot_id=r.id))[0] for r in robots]
            viewer, _ = await create_token(session, "viewer")
            admin, _ = await create_token(session, "admin")
            await session.commit()
            return Seeded(site.id, [r.id for r in robots], tokens, viewer, admin)
    finally:
        await ctx.close()


def serve(settings: Settings, port: int | None = None, workers: bool = True) -> ServerThread:
    """The API (with every worker inside when ``workers``) on a loopback port."""
    return ServerThread(create_app(settings, in_process_workers=workers), port=port)


@asynccontextmanager
async def service_context(settings: Settings) -> AsyncIterator[ServiceContext]:
    """The deployment's database and queues, opened in the test's own event loop."""
    ctx = ServiceContext.open(settings, create_frame_bus)
    try:
        yield ctx
    finally:
        await ctx.close()


async def stored_seqs(settings: Settings, robot_id: int, kind: str = "pose") -> list[int]:
    """Every stored result's frame sequence number of one robot (with repeats, were there any)."""
    async with service_context(settings) as ctx, ctx.sessionmaker() as session:
        rows = await session.scalars(
            select(FrameResult.frame_seq).where(FrameResult.robot_id == robot_id, FrameResult.kind == kind)
        )
        return sorted(rows)
