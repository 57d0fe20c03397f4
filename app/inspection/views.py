"""Routes for inspection missions: a checklist inspected by a Scout, followed live, paused, resumed, aborted,
and its report as JSON, CSV, printable HTML or BCF 3.0.

The mission runner (``workers.mission``) does the work; these routes create missions (an ``item_statuses``
row per checklist item, ``pending``) and change their status, telling dashboards each change as a
``mission_progress`` live event. Supervisors and admins write; viewers read.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.responses import JSONResponse
from sqlalchemy import select

from app.bim.models import Checklist, ChecklistItem
from app.core.auth import READ, WRITE
from app.core.database import SessionDep, get_or_404
from app.core.errors import Problem, invalid_field
from app.core.schemas import RowId
from app.inspection.bcf import to_bcfzip
from app.inspection.missions import after_action, change_of_action
from app.inspection.models import InspectionMission, ItemStatus, Report
from app.inspection.report import MissionReport
from app.inspection.schemas import MissionCreate, MissionOut
from app.inspection.service import mission_out, publish_progress
from app.robots.models import Robot
from app.sites.models import Site

router = APIRouter(prefix="/api/v1", tags=["inspection"])
SCOUT_KIND = "scout"  # the robot kind that inspects
REPORT_MEDIA_TYPES = {
    "json": "application/json",
    "csv": "text/csv; charset=utf-8",
    "html": "text/html; charset=utf-8",
    "bcf": "application/octet-stream",
}


@router.post("/sites/{site_id}/missions", status_code=201, response_model=MissionOut, dependencies=[Depends(WRITE)])
async def create_mission(site_id: RowId, body: MissionCreate, request: Request, session: SessionDep) -> MissionOut:
    """A mission inspecting a checklist of the site with one of its Scouts, ``pending`` until the runner starts it.
    Its items may lie on several storeys: the runner inspects them leg by leg (a region of a storey), the Scout
    set down at each leg's start."""
    await get_or_404(session, Site, site_id, "site")
    checklist = await session.get(Checklist, body.checklist_id)
    if checklist is None or checklist.site_id != site_id:
        raise invalid_field(f"site {site_id} has no checklist {body.checklist_id}", "body", "checklist_id")
    robot = await session.get(Robot, body.robot_id)
    if robot is None or robot.site_id != site_id:
        raise invalid_field(f"site {site_id} has no robot {body.robot_id}", "body", "robot_id")
    if robot.kind != SCOUT_KIND:
        raise invalid_field(f"robot {robot.id} is a {robot.kind}, not a {SCOUT_KIND}", "body", "robot_id")
    item_ids = list(
        await session.scalars(
            select(ChecklistItem.id).where(ChecklistItem.checklist_id == checklist.id).order_by(ChecklistItem.id)
        )
    )
    if not item_ids:
        raise invalid_field(f"checklist {checklist.id} has no items", "body", "checklist_id")
    mission = InspectionMission(
        site_id=site_id,
        checklist_id=checklist.id,
        bim_model_id=checklist.bim_model_id,
        robot_id=robot.id,
        name=body.name or checklist.name,
        status="pending",
    )
    session.add(mission)
    await session.flush()
    session.add_all(ItemStatus(mission_id=mission.id, checklist_item_id=i, status="pending") for i in item_ids)
    await session.commit()
    return await mission_out(session, mission)


@router.get("/sites/{site_id}/missions", response_model=list[MissionOut], dependencies=[Depends(READ)])
async def list_missions(site_id: RowId, session: SessionDep) -> list[MissionOut]:
    await get_or_404(session, Site, site_id, "site")
    query = select(InspectionMission).where(InspectionMission.site_id == site_id).order_by(InspectionMission.id)
    return [await mission_out(session, m) for m in await session.scalars(query)]


@router.get("/missions/{mission_id}", response_model=MissionOut, dependencies=[Depends(READ)])
async def read_mission(mission_id: RowId, session: SessionDep) -> MissionOut:
    """Status, goals done of the plan's, and each item's status so far."""
    return await mission_out(session, await get_or_404(session, InspectionMission, mission_id, "mission"))


async def _act(request: Request, session: SessionDep, mission_id: int, action: str) -> MissionOut:
    mission = await get_or_404(session, InspectionMission, mission_id, "mission")
    mission.status = after_action(mission.status, action)
    await session.commit()
    await publish_progress(request.app.state.ctx, session, mission, change_of_action(action))
    return await mission_out(session, mission)


@router.post("/missions/{mission_id}/pause", response_model=MissionOut, dependencies=[Depends(WRITE)])
async def pause_mission(mission_id: RowId, request: Request, session: SessionDep) -> MissionOut:
    """Hold the Scout (409 unless pending or running)."""
    return await _act(request, session, mission_id, "pause")


@router.post("/missions/{mission_id}/resume", response_model=MissionOut, dependencies=[Depends(WRITE)])
async def resume_mission(mission_id: RowId, request: Request, session: SessionDep) -> MissionOut:
    """Go on at the first goal not visited (409 unless paused)."""
    return await _act(request, session, mission_id, "resume")


@router.post("/missions/{mission_id}/abort", response_model=MissionOut, dependencies=[Depends(WRITE)])
async def abort_mission(mission_id: RowId, request: Request, session: SessionDep) -> MissionOut:
    """End the mission for good (409 once it is over)."""
    return await _act(request, session, mission_id, "abort")


@router.get(
    "/missions/{mission_id}/report",
    dependencies=[Depends(READ)],
    responses={200: {"content": {t: {} for t in REPORT_MEDIA_TYPES.values()}}},
)
async def read_report(
    mission_id: RowId,
    session: SessionDep,
    format: Literal["json", "csv", "html", "bcf"] = Query("json", description="json, csv, html or bcf (3.0 zip)"),
) -> Response:
    """The finished mission's report (404 until it is completed)."""
    await get_or_404(session, InspectionMission, mission_id, "mission")
    row = await session.scalar(select(Report).where(Report.mission_id == mission_id).order_by(Report.id.desc()))
    if row is None:
        raise Problem(404, "Not Found", f"mission {mission_id} has no report yet")
    if format == "json":
        return JSONResponse(row.body)
    report = MissionReport.from_json(row.body)
    body = {"csv": report.to_csv, "html": report.to_html, "bcf": lambda: to_bcfzip(report)}[format]()
    headers = {}
    if format in ("csv", "bcf"):
        suffix = "bcfzip" if format == "bcf" else "csv"
        headers["Content-Disposition"] = f'attachment; filename="mission-{mission_id}.{suffix}"'
    return Response(body, media_type=REPORT_MEDIA_TYPES[format], headers=headers)
