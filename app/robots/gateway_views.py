"""Routes for a robot arm's emergency stop, reached through the broker wherever its gateway runs.

``POST /api/v1/robots/{robot_id}/estop`` publishes the stop on ``gateway.<robot_id>.control``: the robot's
gateway (the gateway worker, or the embedded achiever's simulated site) holds the robot where it is
and stops the command in flight. The robot's pending and running assembly runs are paused, so nothing
sends it on. ``.../estop/release`` lets the gateway take commands again; it does not restart anything
(a supervisor resumes each run, which sends the interrupted step again). Humans only: supervisors and
admins, never a robot's own token.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable

from fastapi import APIRouter, Depends, Request
from sqlalchemy.ext.asyncio import AsyncSession

from app.core.auth import WRITE
from app.core.context import ServiceContext
from app.core.database import SessionDep, get_or_404
from app.core.schemas import OrmModel, RowId
from app.robots.gateway_bus import ESTOP, RELEASE, control_message, control_topic
from app.robots.models import Robot

router = APIRouter(prefix="/api/v1/robots", tags=["robots"])

EstopReaction = Callable[[ServiceContext, AsyncSession, int], Awaitable[list[int]]]
"""What another domain does when a robot is stopped, given the robot's id: the ids of the runs it paused.
``app.main`` wires them into ``app.state.estop_reactions`` (assembly's ``pause_runs``), so robots imports
no domain that drives robots."""


class EstopOut(OrmModel):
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
    reactions: list[EstopReaction] = request.app.state.estop_reactions
    paused = [run_id for react in reactions for run_id in await react(request.app.state.ctx, session, robot_id)]
    return EstopOut(robot_id=robot_id, action=ESTOP, paused_runs=paused)


@router.post("/{robot_id}/estop/release", response_model=EstopOut, dependencies=[Depends(WRITE)])
async def release_emergency_stop(robot_id: RowId, request: Request, session: SessionDep) -> EstopOut:
    """Let the arm's gateway take commands again; paused runs stay paused until resumed."""
    await _publish(request, session, robot_id, RELEASE)
    return EstopOut(robot_id=robot_id, action=RELEASE, paused_runs=[])
