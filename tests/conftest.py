"""Shared fixtures: a migrated SQLite per test, the app on httpx's ASGI transport, a token per role.

``INSITU_REQUIRE_SERVICES=1`` (set by .ci/run) turns a missing PostgreSQL or Redis, shared data set or browser
into a failure instead of a skip (:func:`require_service`, :func:`shared_data`).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import AsyncIterator
from pathlib import Path

import httpx
import pytest
from alembic import command
from sqlalchemy.ext.asyncio import AsyncSession

from app.auth.service import create_token
from app.core.database import alembic_config
from app.core.settings import Settings
from app.main import create_app
from app.robots.models import Robot
from app.sites.models import Site

os.environ.setdefault("YOLO_OFFLINE", "1")
# One estimator process per test server (the default is one per core): the suite starts many servers on two
# shared cores, and none needs more.
os.environ.setdefault("INSITU_POSE_PROCESSES", "1")

POSTGRES_URL = os.environ.get("INSITU_TEST_POSTGRES_URL", "postgresql+asyncpg://postgres@127.0.0.1:5432/test")
REDIS_URL = os.environ.get("INSITU_TEST_REDIS_URL", "redis://127.0.0.1:6379/15")


async def site_with_robots(session: AsyncSession, *kinds: str, site_name: str = "site") -> tuple[Site, list[Robot]]:
    """A site with one robot of each of ``kinds`` (named after its kind, numbered when repeated), flushed."""
    site = Site(name=site_name)
    session.add(site)
    await session.flush()
    names = [kind if kinds.count(kind) == 1 else f"robot-{i}" for i, kind in enumerate(kinds, start=1)]
    robots = [Robot(site_id=site.id, name=name, kind=kind) for name, kind in zip(names, kinds, strict=True)]
    session.add_all(robots)
    await session.flush()
    return site, robots


def require_service(name: str, reachable: bool) -> None:
    """Skip (or, under INSITU_REQUIRE_SERVICES=1, fail) a test whose service, shared data or tool is absent:
    the one rule of every such test, so CI never passes on skips."""
    if reachable:
        return
    message = f"{name} is not reachable"
    if os.environ.get("INSITU_REQUIRE_SERVICES") == "1":
        pytest.fail(message + " and INSITU_REQUIRE_SERVICES=1")
    pytest.skip(message)


def shared_data(path: Path, what: str) -> Path:
    """``path`` in ``../shared`` (data read at test time, never copied into the repository), by
    :func:`require_service`'s rule: a skip when it is absent, a failure under INSITU_REQUIRE_SERVICES=1."""
    require_service(f"{what} ({path})", path.exists())
    return path


@pytest.fixture(scope="session")
def migrated_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One SQLite file migrated to head; each test gets a copy."""
    path = tmp_path_factory.mktemp("template") / "insitu.sqlite3"
    command.upgrade(alembic_config(f"sqlite+aiosqlite:///{path}"), "head")
    return path


@pytest.fixture
def settings(tmp_path: Path, migrated_template: Path) -> Settings:
    shutil.copy(migrated_template, tmp_path / "insitu.sqlite3")
    return Settings(data_dir=tmp_path, database_url="", broker_url="memory://")


class Tokens(dict[str, str]):
    """Role -> bearer secret; the robot token belongs to ``robot_id``, and ``other_robot_id`` is not its own."""

    robot_id: int
    other_robot_id: int
    site_id: int

    def header(self, role: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {self[role]}"}


@pytest.fixture
async def app(settings: Settings) -> AsyncIterator:
    application = create_app(settings)
    async with application.router.lifespan_context(application):
        yield application


@pytest.fixture
async def client(app) -> AsyncIterator[httpx.AsyncClient]:
    transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
    async with httpx.AsyncClient(transport=transport, base_url="http://insitu.test") as http:
        yield http


@pytest.fixture
async def tokens(app) -> Tokens:
    out = Tokens()
    async with app.state.sessionmaker() as session:
        site, robots = await site_with_robots(session, "scout", "scout", site_name="test site")
        for role in ("admin", "supervisor", "viewer"):
            out[role], _ = await create_token(session, role, name=role)
        out["robot"], _ = await create_token(session, "robot", robot_id=robots[0].id, name="robot")
        await session.commit()
        out.robot_id, out.other_robot_id, out.site_id = robots[0].id, robots[1].id, site.id
    return out
