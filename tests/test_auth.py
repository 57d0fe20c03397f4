"""Tokens: issued once, stored hashed, revocable; robot tokens bound to one robot."""

from __future__ import annotations

import json
import subprocess
import sys

from sqlalchemy import select

from app.auth.models import ApiToken
from app.auth.service import hash_token


async def test_issued_token_works_and_is_stored_only_hashed(app, client, tokens) -> None:
    response = await client.post(
        "/api/v1/tokens", json={"role": "viewer", "name": "dashboard"}, headers=tokens.header("admin")
    )
    assert response.status_code == 201
    secret = response.json()["token"]
    assert secret.startswith("ins_")
    async with app.state.sessionmaker() as session:
        rows = list(await session.scalars(select(ApiToken)))
    assert all(secret not in (r.token_sha256, r.name) for r in rows)
    assert any(r.token_sha256 == hash_token(secret) for r in rows)
    listed = await client.get("/api/v1/sites", headers={"Authorization": f"Bearer {secret}"})
    assert listed.status_code == 200


async def test_revoked_token_is_refused(client, tokens) -> None:
    created = (await client.post("/api/v1/tokens", json={"role": "supervisor"}, headers=tokens.header("admin"))).json()
    headers = {"Authorization": f"Bearer {created['token']}"}
    assert (await client.get("/api/v1/sites", headers=headers)).status_code == 200
    assert (await client.delete(f"/api/v1/tokens/{created['id']}", headers=tokens.header("admin"))).status_code == 204
    assert (await client.get("/api/v1/sites", headers=headers)).status_code == 401


async def test_robot_token_needs_an_existing_robot(client, tokens) -> None:
    missing = await client.post("/api/v1/tokens", json={"role": "robot"}, headers=tokens.header("admin"))
    assert missing.status_code == 422
    assert missing.json()["errors"][0]["loc"] == ["body", "robot_id"]
    unknown = await client.post(
        "/api/v1/tokens", json={"role": "robot", "robot_id": 9999}, headers=tokens.header("admin")
    )
    assert unknown.status_code == 422
    ok = await client.post(
        "/api/v1/tokens", json={"role": "robot", "robot_id": tokens.robot_id}, headers=tokens.header("admin")
    )
    assert ok.status_code == 201
    assert ok.json()["robot_id"] == tokens.robot_id


def test_cli_token_create_prints_a_working_token(settings) -> None:
    env = {"INSITU_DATA_DIR": str(settings.data_dir), "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "token", "create", "--role", "viewer", "--json"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    created = json.loads(out.stdout)
    assert created["role"] == "viewer" and created["token"].startswith("ins_")


def test_cli_refuses_an_unmigrated_database(tmp_path) -> None:
    env = {"INSITU_DATA_DIR": str(tmp_path), "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "token", "create", "--role", "admin"],
        capture_output=True,
        text=True,
        env=env,
    )
    assert out.returncode == 2
    assert "run `insitu db upgrade`" in out.stderr
