"""API types of robots."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import Field

from app.core.schemas import ApiModel, OrmModel


class RobotCreate(ApiModel):
    site_id: int
    name: str = Field(min_length=1, max_length=200)
    kind: Literal["kuka", "scout"]


class RobotOut(OrmModel):
    id: int
    site_id: int
    name: str
    kind: str
    last_seen_at: datetime | None
    state: dict[str, Any]
    created_at: datetime
