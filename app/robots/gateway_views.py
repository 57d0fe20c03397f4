"""Routes for a robot's emergency stop, reached through the broker wherever its gateway runs.

The stop is a latch the database keeps (``app.robots.estop_latch``): ``POST /api/v1/robots/{robot_id}/estop``
logs a stop by the caller's token, then publishes it on ``gateway.<robot_id>.control``; the robot's gateway
(the gateway worker, or the embedded achiever's simulated site) holds the robot where it is and stops the
command in flight, and a gateway that starts later comes up stopped. The robot's pending and running assembly
runs are paused, so nothing sends it on. Only ``.../estop/release``, logged in the same way, clears the latch
and lets the gateway take commands again; it does not restart anything (a supervisor resumes each run, which
sends the interrupted step again). Both are for humans only: supervisors and admins, never a robot's own token.
``GET .../estop`` says whether the robot is stopped, with its latest stops and releases (who and when).
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request
from sqlalchemy.ext.asyncio import AsyncSession

from app.auth.service import Principal
from app.core.auth import READ, WRITE
from app.core.context import ServiceContext
from app.core.database import SessionDep, get_or_404
from app.core.schemas import OrmModel, RowId
from app.robots.arm.rsi import RSI_RESTART, controller_topic, rsi_restart_message
from app.robots.estop_latch import latest_events, record_event
from app.robots.gateway_bus import ESTOP, RELEASE, control_message, control_topic
from app.robots.models import EstopEvent, Robot

router = APIRouter(prefix="/api/v1/robots", tags=["robots"])

EstopReaction = Callable[[ServiceContext, AsyncSession, int], Awaitable[list[int]]]
"""What another domain does when a robot is stopped, given the robot's id: the ids of the runs it paused.
``app.main`` wires them into ``app.state.estop_reactions`` (assembly's ``pause_runs``), so robots imports
no domain that drives robots."""


class EstopOut(OrmModel):
    robot_id: int
    action: str
    event_id: int  # the logged stop or release (its latch event)
    estopped: bool  # the latch after it
    paused_runs: list[int]


class EstopEventOut(OrmModel):
    """One stop or release: who (the token's id, name and role) and when."""

    id: int
    action: str
    token_id: int | None
    token_name: str
    role: str
    created_at: datetime


class EstopLatchOut(OrmModel):
    robot_id: int
    estopped: bool
    events: list[EstopEventOut]  # newest first


async def _log_and_publish(
    request: Request, session: AsyncSession, robot_id: int, action: str, principal: Principal
) -> EstopEvent:
    """Log ``action`` by ``principal`` and commit it, then publish it. Stored before it is published, a gateway
    starting in between reads it; should the broker fail, the gateways still read it within
    ``workers.gateway.bus.LATCH_RECHECK_S``."""
    await get_or_404(session, Robot, robot_id, "robot")
    event = await record_event(session, robot_id, action, principal)
    await session.commit()
    ctx = request.app.state.ctx
    await ctx.broker.publish(control_topic(ctx.settings.key_prefix, robot_id), control_message(action, event.id))
    return event


@router.post("/{robot_id}/estop", response_model=EstopOut)
async def emergency_stop(
    robot_id: RowId, request: Request, session: SessionDep, principal: Annotated[Principal, Depends(WRITE)]
) -> EstopOut:
    """Latch the stop: hold the arm where it is and pause its pending and running runs."""
    event = await _log_and_publish(request, session, robot_id, ESTOP, principal)
    reactions: list[EstopReaction] = request.app.state.estop_reactions
    paused = [run_id for react in reactions for run_id in await react(request.app.state.ctx, session, robot_id)]
    return EstopOut(robot_id=robot_id, action=ESTOP, event_id=event.id, estopped=True, paused_runs=paused)


@router.post("/{robot_id}/estop/release", response_model=EstopOut)
async def release_emergency_stop(
    robot_id: RowId, request: Request, session: SessionDep, principal: Annotated[Principal, Depends(WRITE)]
) -> EstopOut:
    """Clear the latch: the arm's gateway takes commands again; paused runs stay paused until resumed."""
    event = await _log_and_publish(request, session, robot_id, RELEASE, principal)
    return EstopOut(robot_id=robot_id, action=RELEASE, event_id=event.id, estopped=False, paused_runs=[])


class RsiRestartOut(OrmModel):
    robot_id: int
    action: str


@router.post("/{robot_id}/rsi/restart", response_model=RsiRestartOut)
async def restart_rsi(
    robot_id: RowId, request: Request, session: SessionDep, principal: Annotated[Principal, Depends(WRITE)]
) -> RsiRestartOut:
    """Start the arm's RSI again after its controller stopped it (late replies, a correction over its limit):
    the operator's act, which a KR C4 never does by itself. Reaches the controller on its operator topic."""
    await get_or_404(session, Robot, robot_id, "robot")
    ctx = request.app.state.ctx
    topic = controller_topic(ctx.settings.key_prefix, robot_id)
    await ctx.broker.publish(topic, rsi_restart_message(principal.token_id))
    return RsiRestartOut(robot_id=robot_id, action=RSI_RESTART)


@router.get("/{robot_id}/estop", response_model=EstopLatchOut, dependencies=[Depends(READ)])
async def read_emergency_stop(
    robot_id: RowId,
    session: SessionDep,
    limit: Annotated[int, Query(ge=1, le=1000, description="How many of the latest events to list.")] = 100,
) -> EstopLatchOut:
    """Whether the robot is stopped (its latest event is a stop), with its latest stops and releases."""
    await get_or_404(session, Robot, robot_id, "robot")
    events = await latest_events(session, robot_id, limit)
    return EstopLatchOut(
        robot_id=robot_id,
        estopped=bool(events) and events[0].action == ESTOP,
        events=[EstopEventOut.model_validate(e) for e in events],
    )
