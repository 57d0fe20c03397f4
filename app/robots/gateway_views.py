"""Routes for a robot arm's emergency stop, reached through the broker wherever its gateway runs.

``POST /api/v1/robots/{robot_id}/estop`` publishes the stop on ``gateway.<robot_id>.control``: the robot's
gateway (the gateway worker, or the embedded achiever's simulated site) holds the robot where it is
and stops the command in flight. The robot's pending and running assembly runs are paused, so nothing
sends it on. ``.../estop/release`` lets the gateway take commands again; it does not restart anything
(a supervisor resumes each run, which sends the interrupted step again). Humans only: supervisors and
admins, never a robot's own token.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from sqlalchemy import select

from app.assembly.achiever import RunStatus
from app.assembly.models import AssemblyRun
from app.assembly.progress import publish_stored
from app.core.auth import WRITE
from app.core.database import SessionDep, get_or_404
from app.core.schemas import ApiModel, RowId
from app.robots.gateway_bus import ESTOP, RELEASE, control_message, control_topic
from app.robots.models import Robot

router = APIRouter(prefix="/api/v1/robots", tags=["robots"])


class EstopOut(ApiModel):
    robot_id: int
    action: str
    paused_runs: list[int]


async def _publish(request: Request, session: SessionDep, robot_id: int, action: str) -> None:
    await get_or_404(session, Robot, robot_id, "robot")
    ctx = request.app.state.ctx
    await ctx.broker.publish(control_topic(ctx.settings.key_prefix, robot_id), control_message(action))


@router.post("/{robot_id}/estop", response_model=EstopOut, dependencies=[Depends(WRITE)])
async def emergency_stop(robot_id: RowId, request: Request, session: SessionDep) -> EstopOut:
    """Hold the arm where it is and pause its pending and running runs."""
    await _publish(request, session, robot_id, ESTOP)
    active = (str(RunStatus.pending), str(RunStatus.running))
    runs = list(
        await session.scalars(
            select(AssemblyRun).where(AssemblyRun.robot_id == robot_id, AssemblyRun.status.in_(active))
        )
    )
    for run in runs:
        run.status, run.error = str(RunStatus.paused), "emergency stop"
    await session.commit()
    await publish_stored(request.app.state.ctx, session, runs, "paused")
    return EstopOut(robot_id=robot_id, action=ESTOP, paused_runs=[run.id for run in runs])


@router.post("/{robot_id}/estop/release", response_model=EstopOut, dependencies=[Depends(WRITE)])
async def release_emergency_stop(robot_id: RowId, request: Request, session: SessionDep) -> EstopOut:
    """Let the arm's gateway take commands again; paused runs stay paused until resumed."""
    await _publish(request, session, robot_id, RELEASE)
    return EstopOut(robot_id=robot_id, action=RELEASE, paused_runs=[])
