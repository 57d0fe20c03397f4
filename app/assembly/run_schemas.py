"""API types of assembly runs (``/api/v1/runs``): a plan being achieved by a robot, step by step."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import Field

from app.core.schemas import ROW_ID_MAX, ApiModel, OrmModel


class RunCreate(ApiModel):
    plan_id: int = Field(ge=1, le=ROW_ID_MAX, description="The stored plan to achieve")
    robot_id: int | None = Field(None, ge=1, le=ROW_ID_MAX, description="The arm that builds it")


class RunOut(OrmModel):
    id: int
    plan_id: int
    robot_id: int | None
    status: str = Field(description="pending | running | paused | aborted | completed | failed")
    last_completed_step: int = Field(description="Index of the last completed plan step (-1: none)")
    current_step: int | None = Field(description="Index of the step in flight or next (None when over)")
    step_count: int
    error: str | None
    created_at: datetime
    updated_at: datetime


class StepRecordOut(OrmModel):
    step_index: int
    command: dict[str, Any] = Field(description="What the gateway was sent, robot base frame (metres)")
    poses_used: dict[str, Any] = Field(description="Frame -> T_base_frame (4x4, metres) and its age_s")
    completed_at: datetime
