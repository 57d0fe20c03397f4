"""API types of tokens."""

from __future__ import annotations

from datetime import datetime

from pydantic import Field

from app.auth.service import Role
from app.core.schemas import ROW_ID_MAX, ApiModel, OrmModel


class TokenCreate(ApiModel):
    role: Role = Field(strict=False)
    robot_id: int | None = Field(None, ge=1, le=ROW_ID_MAX, description="Required for, and only for, role robot")
    name: str = Field("", max_length=200)


class TokenOut(OrmModel):
    id: int
    role: Role
    robot_id: int | None
    name: str
    created_at: datetime
    revoked_at: datetime | None


class TokenCreated(TokenOut):
    token: str = Field(description="The bearer secret; shown only this once")


class Me(ApiModel):
    """Who the calling token is."""

    role: Role
    robot_id: int | None = Field(description="The robot of a robot's token; None for people")
