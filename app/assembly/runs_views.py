"""Routes for assembly runs: start a plan on a robot, follow it step by step, pause, resume, abort.

The achiever worker does the work; these routes only create runs and change their status (pause takes
effect after the step in flight). Supervisors and admins write; viewers read.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path
from sqlalchemy import func, select

from app.assembly.models import AssemblyRun, AssemblyStepRecord, Plan, PlanStep
from app.assembly.run_schemas import RunCreate, RunOut, StepRecordOut
from app.assembly.runs import after_action, current_step
from app.assembly.schemas import ROW_ID_MAX
from app.core.auth import READ, WRITE
from app.core.database import SessionDep
from app.core.errors import Problem
from app.robots.models import Robot

router = APIRouter(prefix="/api/v1/runs", tags=["assembly"])
IdPath = Annotated[int, Path(ge=1, le=ROW_ID_MAX)]


async def _step_count(session: SessionDep, plan_id: int) -> int:
    query = select(func.count()).select_from(PlanStep).where(PlanStep.plan_id == plan_id)
    return int(await session.scalar(query) or 0)


async def _run_out(session: SessionDep, run: AssemblyRun) -> RunOut:
    steps = await _step_count(session, run.plan_id)
    return RunOut(
        id=run.id,
        plan_id=run.plan_id,
        robot_id=run.robot_id,
        status=run.status,
        last_completed_step=run.last_completed_step,
        current_step=current_step(run.status, run.last_completed_step, steps),
        step_count=steps,
        error=run.error,
        created_at=run.created_at,
        updated_at=run.updated_at,
    )


async def _get_run(session: SessionDep, run_id: int) -> AssemblyRun:
    run = await session.get(AssemblyRun, run_id)
    if run is None:
        raise Problem(404, "Not Found", f"no run {run_id}")
    return run


@router.post("", status_code=201, response_model=RunOut, dependencies=[Depends(WRITE)])
async def create_run(body: RunCreate, session: SessionDep) -> RunOut:
    """A new run of a stored plan, ``pending`` until the achiever worker starts it."""
    if await session.get(Plan, body.plan_id) is None:
        raise Problem(404, "Not Found", f"no plan {body.plan_id}")
    if body.robot_id is not None and await session.get(Robot, body.robot_id) is None:
        raise Problem(404, "Not Found", f"no robot {body.robot_id}")
    run = AssemblyRun(plan_id=body.plan_id, robot_id=body.robot_id, status="pending")
    session.add(run)
    await session.commit()
    return await _run_out(session, run)


@router.get("", response_model=list[RunOut], dependencies=[Depends(READ)])
async def list_runs(session: SessionDep) -> list[RunOut]:
    runs = await session.scalars(select(AssemblyRun).order_by(AssemblyRun.id))
    return [await _run_out(session, run) for run in runs]


@router.get("/{run_id}", response_model=RunOut, dependencies=[Depends(READ)])
async def read_run(run_id: IdPath, session: SessionDep) -> RunOut:
    """Status, the current step and the last one completed."""
    return await _run_out(session, await _get_run(session, run_id))


@router.get("/{run_id}/steps", response_model=list[StepRecordOut], dependencies=[Depends(READ)])
async def read_run_steps(run_id: IdPath, session: SessionDep) -> list[StepRecordOut]:
    """Every completed step: the command sent and the poses it used."""
    await _get_run(session, run_id)
    query = (
        select(AssemblyStepRecord).where(AssemblyStepRecord.run_id == run_id).order_by(AssemblyStepRecord.step_index)
    )
    return [StepRecordOut.model_validate(r) for r in await session.scalars(query)]


async def _act(session: SessionDep, run_id: int, action: str) -> RunOut:
    run = await _get_run(session, run_id)
    run.status = str(after_action(run.status, action))
    await session.commit()
    return await _run_out(session, run)


@router.post("/{run_id}/pause", response_model=RunOut, dependencies=[Depends(WRITE)])
async def pause_run(run_id: IdPath, session: SessionDep) -> RunOut:
    """Stop after the step in flight (409 unless pending or running)."""
    return await _act(session, run_id, "pause")


@router.post("/{run_id}/resume", response_model=RunOut, dependencies=[Depends(WRITE)])
async def resume_run(run_id: IdPath, session: SessionDep) -> RunOut:
    """Go on from the first step not completed (409 unless paused)."""
    return await _act(session, run_id, "resume")


@router.post("/{run_id}/abort", response_model=RunOut, dependencies=[Depends(WRITE)])
async def abort_run(run_id: IdPath, session: SessionDep) -> RunOut:
    """End the run for good (409 once it is over)."""
    return await _act(session, run_id, "abort")
