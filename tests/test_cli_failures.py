"""The service commands answer what they know has gone wrong (a bad setting, a database missing or unreachable,
the broker unreachable, the port taken) in one line on stderr with exit code 2, never a traceback; ``insitu db
upgrade`` creates a missing PostgreSQL database (the README's distributed commands, run verbatim)."""

from __future__ import annotations

import asyncio
import os
import shutil
import socket
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from app.core.server_thread import free_port
from tests.conftest import require_service
from tests.pg import PG_HOST, PG_PORT, PG_USER, _admin, postgres_reachable

REPO = Path(__file__).resolve().parents[1]
CLOSED = "127.0.0.1:1"  # nothing listens on port 1


def insitu(*argv: str, env: dict[str, str], timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *argv],
        cwd=REPO,
        env={**os.environ, "YOLO_OFFLINE": "1", **env},
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def assert_one_line(result: subprocess.CompletedProcess[str], *words: str) -> str:
    """Exit code 2 and one ``insitu:`` line on stderr (logging aside) that says ``words``."""
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("insitu:")]
    assert len(lines) == 1, result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def sqlite_env(tmp_path: Path, migrated_template: Path) -> dict[str, str]:
    shutil.copy(migrated_template, tmp_path / "insitu.sqlite3")
    return {"INSITU_DATA_DIR": str(tmp_path), "INSITU_DATABASE_URL": "", "INSITU_BROKER_URL": "memory://"}


@pytest.mark.parametrize("argv", [("db", "upgrade"), ("db", "current"), ("token", "create", "--role", "admin")])
def test_an_unreachable_database_is_one_line(argv: tuple[str, ...], tmp_path: Path) -> None:
    env = {"INSITU_DATA_DIR": str(tmp_path), "INSITU_DATABASE_URL": f"postgresql+asyncpg://postgres@{CLOSED}/insitu"}
    assert_one_line(insitu(*argv, env=env), "database is unreachable", CLOSED.replace(":", "', "))


@pytest.mark.parametrize(
    ("setting", "value", "named"),
    [
        ("INSITU_DATABASE_URL", "nosuchdb://x/y", "INSITU_DATABASE_URL"),
        ("INSITU_BROKER_URL", "kafka://127.0.0.1:9092", "INSITU_BROKER_URL"),
        ("INSITU_POSE_PROCESSES", "many", "INSITU_POSE_PROCESSES"),
    ],
)
def test_a_bad_setting_is_one_line_that_names_it(sqlite_env, setting: str, value: str, named: str) -> None:
    assert_one_line(insitu("worker", "jobs", env={**sqlite_env, setting: value}), named)


def test_an_unreachable_broker_is_one_line(sqlite_env) -> None:
    env = {**sqlite_env, "INSITU_BROKER_URL": f"redis://{CLOSED}/0"}
    assert_one_line(insitu("worker", "jobs", env=env), "broker is unreachable", CLOSED)
    assert_one_line(insitu("serve", "--port", str(free_port()), env=env), "broker is unreachable")


def test_a_port_in_use_is_one_line(sqlite_env) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert_one_line(insitu("serve", "--port", str(port), env=sqlite_env), f"127.0.0.1:{port} is in use")


def test_serve_in_the_distributed_mode_says_how_to_get_the_first_admin_token(sqlite_env) -> None:
    server = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(free_port())],
        cwd=REPO,
        env={**os.environ, **sqlite_env},
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        first = server.stdout.readline() if server.stdout else ""
    finally:
        server.terminate()
        server.wait(timeout=30)
    assert "insitu token create --role admin" in first


@pytest.mark.services
def test_db_upgrade_creates_a_missing_postgres_database_then_tokens_work() -> None:
    require_service("PostgreSQL", postgres_reachable())
    name = f"insitu_test_{uuid.uuid4().hex[:10]}"
    url = f"postgresql+asyncpg://{PG_USER}@{PG_HOST}:{PG_PORT}/{name}"
    env = {"INSITU_DATABASE_URL": url, "INSITU_BROKER_URL": "memory://"}
    try:
        missing = insitu("token", "create", "--role", "admin", env=env)
        assert_one_line(missing, f'database "{name}" does not exist', "insitu db upgrade")
        upgraded = insitu("db", "upgrade", env=env)
        assert upgraded.returncode == 0, upgraded.stderr
        assert f"insitu: created database {name}" in upgraded.stderr
        again = insitu("db", "upgrade", env=env)
        assert again.returncode == 0 and "created" not in again.stderr, again.stderr
        token = insitu("token", "create", "--role", "admin", env=env)
        assert token.returncode == 0 and token.stdout.startswith("ins_"), token.stderr
    finally:
        asyncio.run(_admin(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
