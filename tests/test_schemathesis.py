"""Property-based run of the whole OpenAPI (schemathesis) with every one of its checks: no 5xx, every status
and header a route answers is documented, responses match their schemas, invalid data is refused and valid data
accepted, 405 carries the true ``Allow``, auth is not ignored.

The budget is bounded (``INSITU_SCHEMATHESIS_EXAMPLES`` examples per operation, 25 by default) so CI stays short.
Every run draws a fresh seed and prints it (``schemathesis seed N``); ``INSITU_SCHEMATHESIS_SEED=N`` replays it.
"""

from __future__ import annotations

import asyncio
import os
import random
import shutil
from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from hypothesis import seed as hypothesis_seed
from schemathesis.checks import CHECKS, load_all_checks
from schemathesis.specs.openapi.checks import negative_data_rejection, positive_data_acceptance

from app.auth.service import create_token
from app.core.context import ServiceContext
from app.core.server_thread import ServerThread
from app.core.settings import Settings
from app.main import create_app
from app.sites.models import Site
from app.streaming.frame_bus import create_frame_bus

EXAMPLES = int(os.environ.get("INSITU_SCHEMATHESIS_EXAMPLES", "25"))
SEED = int(os.environ.get("INSITU_SCHEMATHESIS_SEED") or random.SystemRandom().randrange(2**32))


def _refused_for_its_meaning(response: Any) -> bool:
    """A refusal no JSON Schema can foresee: a 422 whose every error is a check of meaning (a row the body names
    is missing, a K with a negative focal length, bytes that are no image: ``invalid_field``, ``InputError`` or a
    model validator, so no pydantic type error), or a 406 to an Accept the route cannot answer. A 422 of
    pydantic's own (a wrong type, a missing field) for schema-valid data still fails: schema and validator
    disagree."""
    if response.status_code == 406:
        return True
    errors = response.json().get("errors") if response.status_code == 422 else None
    return bool(errors) and all(error.get("type", "value_error") == "value_error" for error in errors)


@schemathesis.check
def positive_data_acceptance_but_for_meaning(ctx: Any, response: Any, case: Any) -> bool | None:
    """schemathesis' ``positive_data_acceptance``, less :func:`_refused_for_its_meaning`."""
    if _refused_for_its_meaning(response):
        return None
    return positive_data_acceptance(ctx, response, case)


@schemathesis.check
def negative_data_rejection_or_413(ctx: Any, response: Any, case: Any) -> bool | None:
    """schemathesis' ``negative_data_rejection``, where a 413 (a body over the route's limit, refused before it
    is read: README, body limits) is a rejection too."""
    if response.status_code == 413:
        return None
    return negative_data_rejection(ctx, response, case)


load_all_checks()
_REPLACED = {positive_data_acceptance, negative_data_rejection}
_OURS = [positive_data_acceptance_but_for_meaning, negative_data_rejection_or_413]
ALL_CHECKS = [check for check in CHECKS.get_all() if check not in _REPLACED and check not in _OURS] + _OURS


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
def live_api(request: pytest.FixtureRequest, tmp_path_factory, migrated_template) -> Iterator[tuple[str, str]]:
    """The app on a real port, its database seeded with a site and an admin token; says the run's seed."""
    plugins = request.config.pluginmanager
    with plugins.get_plugin("capturemanager").global_and_fixture_disabled():  # shown even when the run passes
        plugins.get_plugin("terminalreporter").write_line(
            f"schemathesis seed {SEED} (replay: INSITU_SCHEMATHESIS_SEED={SEED}), {EXAMPLES} examples per operation"
        )
    data_dir = tmp_path_factory.mktemp("schemathesis")
    shutil.copy(migrated_template, data_dir / "insitu.sqlite3")
    settings_ = Settings(data_dir=data_dir, database_url="", broker_url="memory://")
    admin = asyncio.run(_seed(settings_))
    with ServerThread(create_app(settings_)) as server:
        yield server.url, admin


schema = schemathesis.openapi.from_dict(create_app(Settings()).openapi())


@schema.parametrize()
@hypothesis_seed(SEED)
@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
def test_api_conforms_to_its_schema(case, live_api) -> None:
    url, admin = live_api
    case.call_and_validate(base_url=url, headers={"Authorization": f"Bearer {admin}"}, checks=ALL_CHECKS)
