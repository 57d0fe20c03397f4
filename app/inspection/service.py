"""Inspection missions in the database, shared by their routes and the mission runner."""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession

from app.bim.models import BimComponent, ChecklistItem
from app.core.context import ServiceContext
from app.inspection.missions import leg_of, progress_event
from app.inspection.models import InspectionMission, ItemStatus, Report
from app.inspection.schemas import MissionItemOut, MissionLegOut, MissionOut
from app.live.topics import publish_live

log = logging.getLogger(__name__)


async def mission_items(session: AsyncSession, mission_id: int) -> list[tuple[ItemStatus, str]]:
    """The mission's item rows in checklist order, each with its component's GUID."""
    rows = await session.execute(
        select(ItemStatus, BimComponent.guid)
        .join(ChecklistItem, ChecklistItem.id == ItemStatus.checklist_item_id)
        .join(BimComponent, BimComponent.id == ChecklistItem.component_id)
        .where(ItemStatus.mission_id == mission_id)
        .order_by(ChecklistItem.id)
    )
    return [(row, guid) for row, guid in rows.all()]


def goal_count(mission: InspectionMission) -> int | None:
    return None if mission.goal_plan is None else len(mission.goal_plan["goals"])


async def mission_out(session: AsyncSession, mission: InspectionMission) -> MissionOut:
    """The mission as the API tells it: its status, goals done, the leg it is on (where a real Scout is set down
    when it is ``awaiting_placement``) and each item's status."""
    items = await mission_items(session, mission.id)
    leg = leg_of(mission.goal_plan, mission.goals_done)
    report_id = await session.scalar(select(Report.id).where(Report.mission_id == mission.id).order_by(Report.id))
    return MissionOut(
        id=mission.id,
        site_id=mission.site_id,
        checklist_id=mission.checklist_id,
        bim_model_id=mission.bim_model_id,
        robot_id=mission.robot_id,
        name=mission.name,
        status=mission.status,
        goals_done=mission.goals_done,
        goal_count=goal_count(mission),
        leg=None if leg is None else MissionLegOut(**{name: leg[name] for name in MissionLegOut.model_fields}),
        items=[MissionItemOut(checklist_item_id=r.checklist_item_id, guid=g, status=r.status) for r, g in items],
        report_id=report_id,
        error=mission.error,
        created_at=mission.created_at,
        started_at=mission.started_at,
        ended_at=mission.ended_at,
    )


async def publish(ctx: ServiceContext, event: dict[str, Any]) -> None:
    """Tell dashboards ``event``, best effort: the stored mission is the truth."""
    try:
        await publish_live(ctx.broker, ctx.settings.key_prefix, event)
    except Exception:
        log.warning("mission %s: %s event not published", event.get("mission_id"), event["type"], exc_info=True)


async def publish_progress(ctx: ServiceContext, session: AsyncSession, mission: InspectionMission, change: str) -> None:
    """Tell dashboards ``change`` of ``mission`` as stored (committed), with the leg it is on (:func:`leg_of`)."""
    counts = Counter(row.status for row, _ in await mission_items(session, mission.id))
    event = progress_event(
        mission.id, mission.robot_id, change, mission.status, mission.goals_done, goal_count(mission), counts,
        mission.error, leg_of(mission.goal_plan, mission.goals_done),
    )  # fmt: skip
    await publish(ctx, event)
