"""API types of robots."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import Field

from app.core.schemas import ROW_ID_MAX, ApiModel, OrmModel
from app.streaming import protocol


class RobotCreate(ApiModel):
    site_id: int = Field(ge=1, le=ROW_ID_MAX)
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


# --- commands (docs/robot-protocol.md, Commands) -----------------------------------------------------------

DEFAULT_COMMAND_EXPIRES_S = 30.0
MAX_COMMAND_EXPIRES_S = 3600.0


class _Expiry(ApiModel):
    expires_in_s: float = Field(
        DEFAULT_COMMAND_EXPIRES_S,
        ge=1.0,
        le=MAX_COMMAND_EXPIRES_S,
        description="seconds the command stays valid; a robot that connects later never gets it",
    )


class GoalCommandIn(protocol.GoalCommand, _Expiry):
    pass


class VelocityCommandIn(protocol.VelocityCommand, _Expiry):
    pass


class ArmCommandIn(protocol.ArmCommand, _Expiry):
    pass


class StopCommandIn(protocol.StopCommand, _Expiry):
    pass


CommandIn = Annotated[GoalCommandIn | VelocityCommandIn | ArmCommandIn | StopCommandIn, Field(discriminator="command")]


class RobotCommandOut(OrmModel):
    id: int
    robot_id: int
    body: dict[str, Any]
    status: str = Field(description="queued | sent | acked | expired")
    created_at: datetime
    expires_at: datetime
    sent_at: datetime | None
    acked_at: datetime | None
