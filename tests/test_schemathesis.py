"""Property-based run of the whole OpenAPI (schemathesis): no 5xx, no response that breaks its own schema.

The budget is bounded (``INSITU_SCHEMATHESIS_EXAMPLES`` examples per operation, 25 by default) so CI stays short.
"""

from __future__ import annotations

import asyncio
import os
import shutil
from collections.abc import Iterator

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import response_schema_conformance

from app.auth.service import create_token
from app.core.context import ServiceContext
from app.core.server_thread import ServerThread
from app.core.settings import Settings
from app.main import create_app
from app.sites.models import Site
from app.streaming.frame_bus import create_frame_bus

EXAMPLES = int(os.environ.get("INSITU_SCHEMATHESIS_EXAMPLES", "25"))


async def _seed(settings_) -> str:
    ctx = ServiceContext.open(settings_, create_frame_bus)
    try:
        async with ctx.sessionmaker() as session:
            session.add(Site(name="schemathesis site"))
            secret, _ = await create_token(session, "admin", name="schemathesis")
            await session.commit()
        return secret
    finally:
        await ctx.close()


@pytest.fixture(scope="module")
def live_api(tmp_path_factory, migrated_template) -> Iterator[tuple[str, str]]:
    data_dir = tmp_path_factory.mktemp("schemathesis")
    shutil.copy(migrated_template, data_dir / "insitu.sqlite3")
    settings_ = Settings(data_dir=data_dir, database_url="", broker_url="memory://")
    admin = asyncio.run(_seed(settings_))
    with ServerThread(create_app(settings_)) as server:
        yield server.url, admin


schema = schemathesis.openapi.from_dict(create_app(Settings()).openapi())


@schema.parametrize()
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case, live_api) -> None:
    url, admin = live_api
    case.call_and_validate(
        base_url=url,
        headers={"Authorization": f"Bearer {admin}"},
        checks=[not_a_server_error, response_schema_conformance],
    )
