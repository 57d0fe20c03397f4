"""API types of inspection missions (``/api/v1/sites/{id}/missions``, ``/api/v1/missions/{id}``)."""

from __future__ import annotations

from datetime import datetime

from pydantic import Field

from app.core.schemas import ROW_ID_MAX, ApiModel


class MissionCreate(ApiModel):
    checklist_id: int = Field(ge=1, le=ROW_ID_MAX, description="A checklist of the site: what to inspect")
    robot_id: int = Field(ge=1, le=ROW_ID_MAX, description="A Scout of the site that inspects it")
    name: str | None = Field(None, min_length=1, max_length=200, description="Default: the checklist's name")


class MissionItemOut(ApiModel):
    checklist_item_id: int
    guid: str
    status: str = Field(description="pending until its goal is visited, then an item status")


class MissionLegOut(ApiModel):
    """The leg of its plan a mission is on: one region of one storey, where the Scout is set down."""

    index: int = Field(description="Its index among the plan's legs, from 0")
    of: int = Field(description="How many legs the plan has")
    storey: str = Field(description="The storey it drives (the BIM's storey name)")
    region: int = Field(description="The region of the storey, from 0 (flats joined only by stairs are two)")
    start_xy: list[float] = Field(
        min_length=2, max_length=2, description="Where to set the Scout down: x, y (m, building frame)"
    )
    items: int = Field(description="Checklist items of the leg")
    first_goal: int = Field(description="Its first goal's index in the plan's goals")
    goals: int = Field(description="Its goal count")
    unreachable: list[str] = Field(description="GUIDs of its items no goal point sees")


class MissionOut(ApiModel):
    id: int
    site_id: int
    checklist_id: int | None
    bim_model_id: int | None
    robot_id: int | None
    name: str
    status: str = Field(
        description="pending | running | paused | awaiting_placement (a real Scout to set down at the next leg's"
        " start, then resume) | completed | aborted | failed"
    )
    goals_done: int = Field(description="Goals visited, over all the plan's legs")
    goal_count: int | None = Field(description="Goals of its plan, over all its legs (None until planned)")
    leg: MissionLegOut | None = Field(
        description="The leg it is on: where to set a real Scout down when awaiting_placement (None until planned)"
    )
    items: list[MissionItemOut]
    report_id: int | None = Field(description="Its report once completed")
    error: str | None
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
