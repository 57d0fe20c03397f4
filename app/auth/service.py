"""Issuing and checking bearer tokens.

A token is ``ins_`` plus 32 random bytes (URL-safe base64); only its SHA-256 is stored, which is enough for a
secret of that entropy (no slow password hash is needed) and lets a lookup be one indexed query.
"""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from enum import StrEnum

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession

from app.auth.models import ApiToken
from app.core.problems import InputError


class Role(StrEnum):
    admin = "admin"
    supervisor = "supervisor"  # posts checklists, designs, missions
    viewer = "viewer"  # the site dashboard: read-only
    robot = "robot"  # bound to one robot: streams and receives only its own


@dataclass(frozen=True)
class Principal:
    """Who is calling."""

    token_id: int
    role: Role
    robot_id: int | None = None


def hash_token(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


async def create_token(
    session: AsyncSession, role: Role | str, *, robot_id: int | None = None, name: str = ""
) -> tuple[str, ApiToken]:
    """Store a new token and return its secret (shown once) with the row. Does not commit."""
    try:
        role = Role(role)
    except ValueError:
        raise InputError.at("Invalid token", f"unknown role {role!r}", "role") from None
    if (role is Role.robot) != (robot_id is not None):
        raise InputError.at(
            "Invalid token", "a robot token needs a robot id, and only a robot token has one", "robot_id"
        )
    secret = "ins_" + secrets.token_urlsafe(32)
    row = ApiToken(name=name, role=role.value, robot_id=robot_id, token_sha256=hash_token(secret))
    session.add(row)
    await session.flush()
    return secret, row


async def authenticate(session: AsyncSession, secret: str) -> Principal | None:
    """The principal of a presented token, or None when it is unknown or revoked."""
    row = await session.scalar(
        select(ApiToken).where(ApiToken.token_sha256 == hash_token(secret), ApiToken.revoked_at.is_(None))
    )
    if row is None:
        return None
    return Principal(token_id=row.id, role=Role(row.role), robot_id=row.robot_id)
