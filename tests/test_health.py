"""Liveness, readiness and metrics."""

from __future__ import annotations

from app.core.broker import RedisBroker


async def test_healthz_is_ok(client) -> None:
    response = await client.get("/healthz")
    assert response.status_code == 200
    assert response.json() == {"status": "ok"}


async def test_readyz_reports_database_and_broker(client) -> None:
    response = await client.get("/readyz")
    assert response.status_code == 200
    assert response.json()["checks"] == {"database": True, "broker": True}


async def test_readyz_reflects_an_unreachable_database(app, client) -> None:
    await app.state.engine.dispose()
    db_file = app.state.settings.data_dir / "insitu.sqlite3"
    db_file.unlink()
    db_file.mkdir()  # a directory where the file was: SQLite cannot open it
    response = await client.get("/readyz")
    assert response.status_code == 503
    assert response.headers["content-type"] == "application/problem+json"
    assert response.json()["checks"] == {"database": False, "broker": True}


async def test_readyz_reflects_an_unreachable_broker(app, client) -> None:
    app.state.broker = RedisBroker("redis://127.0.0.1:1/0")  # nothing listens on port 1
    response = await client.get("/readyz")
    assert response.status_code == 503
    assert response.json()["checks"]["broker"] is False
    await app.state.broker.close()


async def test_metrics_count_requests_by_route_template(client, tokens) -> None:
    await client.get(f"/api/v1/sites/{tokens.site_id}", headers=tokens.header("viewer"))
    text = (await client.get("/metrics")).text
    assert 'insitu_http_requests_total{method="GET",route="/api/v1/sites/{site_id}",status="200"}' in text
    assert "insitu_http_request_duration_seconds_bucket" in text
