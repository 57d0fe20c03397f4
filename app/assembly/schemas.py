"""API types of wall designs, building plans and plan checks (``/api/v1/designs``, ``/api/v1/plans``)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import Field

from app.assembly.sequence import APPROACH_M
from app.core.schemas import ROW_ID_MAX, ApiModel, FiniteFloat, OrmModel

MAX_PLAN_CHARS = 1_000_000


class BlockOut(OrmModel):
    name: str = Field(description="c<course>b<index>, e.g. c1b4")
    course: int
    position_m: list[float] = Field(description="Block centre in the design's building frame, metres")
    yaw_deg: float
    support_fraction: float = Field(description="Share of the bottom face resting on the course below")


class CollisionOut(OrmModel):
    a: str
    b: str
    depth_m: float = Field(description="Interpenetration along the least-overlap axis, metres")


class DesignSummary(OrmModel):
    id: int
    site_id: int | None
    name: str
    courses: int
    created_at: datetime


class DesignOut(DesignSummary):
    design: dict[str, Any] = Field(description="The design JSON as posted (docs/wall-design.md)")
    blocks: list[BlockOut]
    collisions: list[CollisionOut]
    unsupported: list[str] = Field(description="Blocks not supported by the course below (support warnings)")


class PlanGenerate(ApiModel):
    name: str | None = Field(None, min_length=1, max_length=200, description="Default: the design's name")
    allow_collisions: bool = Field(False, description="Plan even if blocks of the layout collide")
    approach_m: FiniteFloat = Field(APPROACH_M, gt=0, le=2.0, description="Approach height above picks and places")


class PlanUpload(ApiModel):
    name: str = Field(min_length=1, max_length=200)
    text: str = Field(max_length=MAX_PLAN_CHARS, description="Plan text (docs/plan-format.md)")
    wall_design_id: int | None = Field(
        None, ge=1, le=ROW_ID_MAX, description="The design it builds, for its block size and staging"
    )


class PlanOut(OrmModel):
    id: int
    wall_design_id: int | None
    name: str
    source: str = Field(description="generated | uploaded")
    step_count: int
    created_at: datetime


class PlanCheckRequest(ApiModel):
    base_pose: list[FiniteFloat] = Field(
        [0.0] * 6,
        min_length=6,
        max_length=6,
        description="Robot base pose in the building frame: x, y, z (mm), a, b, c (deg, KUKA Z-Y'-X'')",
    )
    staging: dict[str, Any] | None = Field(
        None, description='Staged blocks {"blocks": [{"marker_id", "position_m", "yaw_deg"}]}; default: the design\'s'
    )


class StepFailureOut(OrmModel):
    index: int
    line: int
    instruction: str
    reason: str = Field(description="unreachable | collision | unknown_frame | no_pose | nothing_to_grasp | staging")
    detail: str
    block: str = Field("", description="The staged block the step picks or carries (its plan frame); '' if none")
    pose_mm_deg: list[float] | None = Field(
        None, description="The tool pose the step asks for in the building frame: x, y, z (mm), a, b, c (deg)"
    )


class PlanCheckOut(OrmModel):
    ok: bool
    steps_checked: int
    placed: int
    failures: list[StepFailureOut]
    site: str = Field("", description="The site it was checked on: base pose, staging and marker as used")
