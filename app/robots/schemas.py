"""API types of robots."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import Field, ValidationInfo, field_validator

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


# values an arm step takes, as in the plan format: Gripper 0|1; Goto and Shift x y z a b c
ARM_VALUE_COUNTS = {"gripper": 1, "goto": 6, "shift": 6}


class ArmCommandIn(protocol.ArmCommand, _Expiry):
    @field_validator("values")
    @classmethod
    def _as_many_as_its_kind_takes(cls, values: list[float], info: ValidationInfo) -> list[float]:
        kind = info.data.get("kind")
        if kind in ARM_VALUE_COUNTS and len(values) != ARM_VALUE_COUNTS[kind]:
            raise ValueError(f"a {kind} step takes {ARM_VALUE_COUNTS[kind]} values, not {len(values)}")
        if kind == "gripper" and values[0] not in (0, 1):
            raise ValueError("a gripper step is 0 (open) or 1 (close)")
        return values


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
