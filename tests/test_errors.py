"""The error contract: problem+json everywhere, field paths for invalid input, 413 per route, 503 on DB loss."""

from __future__ import annotations

import numpy as np

from app.core.settings import Settings
from app.main import create_app

PROBLEM = "application/problem+json"


async def test_invalid_field_is_a_422_with_its_path(client, tokens) -> None:
    response = await client.post(
        "/api/v1/robots",
        json={"site_id": tokens.site_id, "name": "r", "kind": "drone"},
        headers=tokens.header("supervisor"),
    )
    assert response.status_code == 422
    assert response.headers["content-type"] == PROBLEM
    problem = response.json()
    assert problem["title"] == "Invalid input"
    assert problem["errors"][0]["loc"] == ["body", "kind"]


async def test_a_pose_that_is_not_rigid_is_rejected_where_it_is(client, tokens) -> None:
    scaled = (np.eye(4) * 2).tolist()
    scaled[3][3] = 1.0
    body = {"name": "m1", "bundle": {}, "T_building_marker": scaled}
    response = await client.post(
        f"/api/v1/sites/{tokens.site_id}/markers", json=body, headers=tokens.header("supervisor")
    )
    assert response.status_code == 422
    assert response.json()["errors"][0]["loc"] == ["body", "T_building_marker"]


async def test_non_finite_numbers_are_invalid_input(client, tokens) -> None:
    content = '{"name": "m1", "bundle": {}, "T_building_marker": [[NaN,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}'
    response = await client.post(
        f"/api/v1/sites/{tokens.site_id}/markers",
        content=content,
        headers={**tokens.header("supervisor"), "content-type": "application/json"},
    )
    assert response.status_code == 422
    assert response.headers["content-type"] == PROBLEM


async def test_malformed_json_is_a_422_not_a_500(client, tokens) -> None:
    response = await client.post(
        "/api/v1/sites",
        content=b"{not json",
        headers={**tokens.header("admin"), "content-type": "application/json"},
    )
    assert response.status_code == 422
    assert response.headers["content-type"] == PROBLEM


async def test_unknown_id_is_a_404_problem(client, tokens) -> None:
    response = await client.get("/api/v1/sites/999999", headers=tokens.header("viewer"))
    assert response.status_code == 404
    assert response.json()["status"] == 404
    assert response.headers["content-type"] == PROBLEM


async def test_unknown_route_and_method_are_problems(client) -> None:
    assert (await client.get("/nope")).headers["content-type"] == PROBLEM
    response = await client.put("/healthz")
    assert response.status_code == 405
    assert response.headers["content-type"] == PROBLEM


async def test_duplicate_name_is_a_409_and_keeps_the_first(client, tokens) -> None:
    headers = tokens.header("admin")
    first = await client.post("/api/v1/sites", json={"name": "north tower"}, headers=headers)
    assert first.status_code == 201
    again = await client.post("/api/v1/sites", json={"name": "north tower", "description": "x"}, headers=headers)
    assert again.status_code == 409
    stored = (await client.get(f"/api/v1/sites/{first.json()['id']}", headers=headers)).json()
    assert stored["description"] == ""


async def test_json_body_over_the_limit_is_413(client, tokens, settings) -> None:
    big = "x" * (settings.max_json_bytes + 1)
    response = await client.post(
        "/api/v1/sites", json={"name": "a", "description": big}, headers=tokens.header("admin")
    )
    assert response.status_code == 413
    assert response.headers["content-type"] == PROBLEM


async def test_chunked_body_over_the_limit_is_413(client, tokens, settings) -> None:
    async def chunks():
        for _ in range(settings.max_json_bytes // 65536 + 2):
            yield b" " * 65536

    response = await client.post(
        "/api/v1/sites",
        content=chunks(),
        headers={**tokens.header("admin"), "content-type": "application/json"},
    )
    assert response.status_code == 413


async def test_database_down_is_503_with_retry_after(tmp_path) -> None:
    settings = Settings(data_dir=tmp_path, database_url="postgresql+asyncpg://nobody@127.0.0.1:1/none")
    app = create_app(settings, check_schema=False)
    import httpx

    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as http:
            response = await http.get("/api/v1/sites", headers={"Authorization": "Bearer ins_x"})
    assert response.status_code == 503
    assert response.headers["retry-after"] == str(settings.db_retry_after_s)
    assert response.headers["content-type"] == PROBLEM


async def test_a_lost_race_on_a_unique_name_is_a_409_not_a_500(app, client, tokens) -> None:
    from sqlalchemy import insert

    from app.sites.models import Site

    @app.get("/race-probe")  # a view that skips the name check, as a concurrent request would find it passed
    async def race_probe() -> None:
        async with app.state.sessionmaker() as session:
            await session.execute(insert(Site).values(name="test site", description=""))

    response = await client.get("/race-probe")
    assert response.status_code == 409
    assert response.headers["content-type"] == PROBLEM


async def test_ids_beyond_the_id_columns_are_invalid_input_not_a_driver_error(client, tokens) -> None:
    """PostgreSQL's INTEGER ids end at 2^31 - 1: a larger id in a path or a body is a 422 at its field."""
    response = await client.get(f"/api/v1/sites/{2**31}", headers=tokens.header("viewer"))
    assert response.status_code == 422 and response.json()["errors"][0]["loc"] == ["path", "site_id"]
    body = {"role": "admin", "robot_id": -(10**35)}
    response = await client.post("/api/v1/tokens", json=body, headers=tokens.header("admin"))
    assert response.status_code == 422 and response.json()["errors"][0]["loc"] == ["body", "robot_id"]
    body = {"site_id": 10**30, "name": "r", "kind": "scout"}
    response = await client.post("/api/v1/robots", json=body, headers=tokens.header("supervisor"))
    assert response.status_code == 422 and response.json()["errors"][0]["loc"] == ["body", "site_id"]


async def test_only_database_and_broker_failures_are_503_anything_else_a_500_without_internals(app, client) -> None:
    import redis.exceptions

    failures = {
        "/probe/missing-file": FileNotFoundError(2, "No such file", "/srv/insitu/secret/weights.pt"),
        "/probe/permission": PermissionError(13, "Permission denied", "/srv/insitu/var"),
        "/probe/broker": redis.exceptions.ConnectionError("Error 111 connecting to 127.0.0.1:6379"),
    }

    def failing(failure: Exception):
        async def probe() -> None:
            raise failure

        return probe

    for path, failure in failures.items():
        app.add_api_route(path, failing(failure))
    for path in ("/probe/missing-file", "/probe/permission"):
        response = await client.get(path)
        assert response.status_code == 500 and response.headers["content-type"] == PROBLEM
        assert "retry-after" not in response.headers and "/srv" not in response.text
        assert response.json()["detail"] == "unexpected error"
    response = await client.get("/probe/broker")
    assert response.status_code == 503 and response.headers["content-type"] == PROBLEM
    assert response.json()["type"].endswith("broker-unavailable") and "6379" not in response.text
    assert response.headers["retry-after"] == str(app.state.settings.db_retry_after_s)


async def test_a_405_names_every_method_of_its_path(client, tokens) -> None:
    """Starlette's 405 names the methods of the first route of the path only (``/api/v1/sites``: GET or POST)."""
    for path, allowed in (
        ("/api/v1/sites", "GET, POST"),
        ("/api/v1/tokens/1", "DELETE"),
        ("/healthz", "GET"),
    ):
        response = await client.request("PATCH", path, headers=tokens.header("admin"))
        assert response.status_code == 405 and response.headers["content-type"] == PROBLEM
        assert response.headers["allow"] == allowed


def test_the_schema_documents_the_statuses_every_route_can_answer() -> None:
    operations = {
        (path, method): operation
        for path, item in create_app(Settings()).openapi()["paths"].items()
        for method, operation in item.items()
    }
    assert {"404", "409", "400", "413", "503"} <= set(operations["/api/v1/runs", "post"]["responses"])
    assert {"404", "503"} <= set(operations["/api/v1/sites/{site_id}", "get"]["responses"])
    assert "409" not in operations["/api/v1/sites/{site_id}", "get"]["responses"]
    assert "404" not in operations["/api/v1/sites", "get"]["responses"]
