"""Routes for wall designs and building plans: lay out, plan, upload, fetch and simulate.

Layout and plan checks are CPU work (up to about a second for a 10,000-block wall), so they run in a worker
thread, off the event loop. Supervisors and admins write; viewers read and may simulate a plan (it stores
nothing).
"""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Query
from fastapi.responses import PlainTextResponse
from sqlalchemy import func, select
from sqlalchemy.ext.asyncio import AsyncSession

from app.assembly import plan_format
from app.assembly.models import Plan, PlanStep, WallDesign
from app.assembly.schemas import (
    DesignOut,
    DesignSummary,
    PlanCheckOut,
    PlanCheckRequest,
    PlanGenerate,
    PlanOut,
    PlanUpload,
)
from app.assembly.wall import CollisionsFound, Wall, base_pose, build_wall, layout_report, plan_text, simulate
from app.core.auth import READ, WRITE
from app.core.database import SessionDep, get_or_404
from app.core.errors import Problem
from app.core.problems import InputError, InputProblem
from app.core.schemas import ROW_ID_MAX, RowId
from app.sites.models import Site

designs = APIRouter(prefix="/api/v1/designs", tags=["assembly"])
plans = APIRouter(prefix="/api/v1/plans", tags=["assembly"])
router = APIRouter()

_STEP_KIND = {plan_format.Gripper: "gripper", plan_format.Goto: "goto", plan_format.Shift: "shift"}


def _at(prefix: tuple[str, ...], exc: InputError) -> InputError:
    """The same problems with their field paths inside the request (``body``, ...)."""
    return InputError(exc.title, [InputProblem(p.msg, prefix + p.loc, p.line, p.column) for p in exc.problems])


def _design_out(row: WallDesign) -> DesignOut:
    return DesignOut(
        id=row.id,
        site_id=row.site_id,
        name=row.name,
        courses=row.courses,
        created_at=row.created_at,
        design=row.design,
        **row.layout,
    )


def _plan_out(plan: Plan, step_count: int) -> PlanOut:
    return PlanOut(
        id=plan.id,
        wall_design_id=plan.wall_design_id,
        name=plan.name,
        source=plan.source,
        step_count=step_count,
        created_at=plan.created_at,
    )


async def plan_step_count(session: AsyncSession, plan_id: int) -> int:
    """How many steps the stored plan has (the plan and run views both show it)."""
    return int(await session.scalar(select(func.count()).select_from(PlanStep).where(PlanStep.plan_id == plan_id)) or 0)


def design_row(wall: Wall, design: dict[str, Any], site_id: int | None) -> WallDesign:
    """The stored design: the JSON as posted, with its layout report and course count."""
    report = layout_report(wall)
    return WallDesign(
        site_id=site_id, name=wall.design.name, design=design, courses=report.pop("courses"), layout=report
    )


async def store_plan(session: SessionDep, name: str, source: str, text: str, design_id: int | None) -> PlanOut:
    """Store a plan and one row per instruction; the text must parse (422 with line and column otherwise)."""
    try:
        parsed = plan_format.parse(text)
    except InputError as exc:
        raise _at(("body", "text"), exc) from exc
    plan = Plan(wall_design_id=design_id, name=name, source=source, text=text)
    session.add(plan)
    await session.flush()
    for index, step in enumerate(parsed.steps):
        values: list[Any] = (
            [int(step.closed)] if isinstance(step, plan_format.Gripper) else [*step.xyz_mm, *step.abc_deg]
        )
        frame = step.frame if isinstance(step, plan_format.Goto) else None
        session.add(
            PlanStep(
                plan_id=plan.id, index=index, line=step.line, kind=_STEP_KIND[type(step)], frame=frame, values=values
            )
        )
    await session.commit()
    return _plan_out(plan, len(parsed.steps))


@designs.post("", status_code=201, response_model=DesignOut, dependencies=[Depends(WRITE)])
async def create_design(
    session: SessionDep,
    design: dict[str, Any] = Body(description="Wall design JSON (docs/wall-design.md)"),
    site_id: Annotated[int | None, Query(ge=1, le=ROW_ID_MAX)] = None,
) -> DesignOut:
    """Lay out a design: its blocks, collisions, support warnings and course count."""
    if site_id is not None:
        await get_or_404(session, Site, site_id, "site")
    try:
        wall = await asyncio.to_thread(build_wall, design)
    except InputError as exc:
        raise _at(("body",), exc) from exc
    row = design_row(wall, design, site_id)
    session.add(row)
    await session.commit()
    return _design_out(row)


@designs.get("", response_model=list[DesignSummary], dependencies=[Depends(READ)])
async def list_designs(session: SessionDep) -> list[WallDesign]:
    return list(await session.scalars(select(WallDesign).order_by(WallDesign.id)))


@designs.get("/{design_id}", response_model=DesignOut, dependencies=[Depends(READ)])
async def read_design(design_id: RowId, session: SessionDep) -> DesignOut:
    return _design_out(await get_or_404(session, WallDesign, design_id, "wall design"))


@designs.post("/{design_id}/plan", status_code=201, response_model=PlanOut, dependencies=[Depends(WRITE)])
async def generate_design_plan(design_id: RowId, body: PlanGenerate, session: SessionDep) -> PlanOut:
    """Generate the building plan; 409 with the colliding pairs unless ``allow_collisions``."""
    row = await get_or_404(session, WallDesign, design_id, "wall design")
    wall = await asyncio.to_thread(build_wall, row.design)
    try:
        text = plan_text(wall, allow_collisions=body.allow_collisions, approach_m=body.approach_m)
    except CollisionsFound as exc:
        raise Problem(409, "Conflict", str(exc), kind="layout-collisions", collisions=exc.collisions) from exc
    return await store_plan(session, body.name or row.name, "generated", text, design_id)


@plans.post("", status_code=201, response_model=PlanOut, dependencies=[Depends(WRITE)])
async def upload_plan(body: PlanUpload, session: SessionDep) -> PlanOut:
    """Store a hand-written plan after checking its syntax (errors with line and column)."""
    if body.wall_design_id is not None:
        await get_or_404(session, WallDesign, body.wall_design_id, "wall design")
    return await store_plan(session, body.name, "uploaded", body.text, body.wall_design_id)


@plans.get("", response_model=list[PlanOut], dependencies=[Depends(READ)])
async def list_plans(session: SessionDep) -> list[PlanOut]:
    counts = select(PlanStep.plan_id, func.count().label("n")).group_by(PlanStep.plan_id).subquery()
    rows = await session.execute(
        select(Plan, func.coalesce(counts.c.n, 0)).outerjoin(counts, counts.c.plan_id == Plan.id).order_by(Plan.id)
    )
    return [_plan_out(p, n) for p, n in rows.all()]


@plans.get("/{plan_id}", response_model=PlanOut, dependencies=[Depends(READ)])
async def read_plan(plan_id: RowId, session: SessionDep) -> PlanOut:
    p = await get_or_404(session, Plan, plan_id, "plan")
    return _plan_out(p, await plan_step_count(session, plan_id))


@plans.get(
    "/{plan_id}/text",
    response_class=PlainTextResponse,
    dependencies=[Depends(READ)],
    responses={200: {"content": {"text/plain": {}}, "description": "The plan text"}},
)
async def read_plan_text(plan_id: RowId, session: SessionDep) -> PlainTextResponse:
    return PlainTextResponse((await get_or_404(session, Plan, plan_id, "plan")).text)


@plans.post("/{plan_id}/check", response_model=PlanCheckOut, dependencies=[Depends(READ)])
async def check_stored_plan(plan_id: RowId, body: PlanCheckRequest, session: SessionDep) -> dict[str, Any]:
    """Simulate the plan from a base pose: reach and collisions of every step, failing steps named."""
    p = await get_or_404(session, Plan, plan_id, "plan")
    stored_design = await session.get(WallDesign, p.wall_design_id) if p.wall_design_id is not None else None
    try:
        T_building_base = base_pose(list(body.base_pose))
        wall = await asyncio.to_thread(build_wall, stored_design.design) if stored_design is not None else None
        return await asyncio.to_thread(simulate, plan_format.parse(p.text), T_building_base, wall, body.staging)
    except InputError as exc:
        raise _at(("body",), exc) from exc


router.include_router(designs)
router.include_router(plans)
