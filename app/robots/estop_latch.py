"""A robot's emergency stop as a latch the database keeps: its log of stops and releases, and its state.

Every stop and every release is an :class:`~app.robots.models.EstopEvent` with who (the token, by id, name
and role) and when. The latch is the latest event: stopped while that is a stop, so whatever restarts (the
API, the robot's gateway, a second gateway beside it) finds the robot stopped until a person releases it.
The API publishes each event on the robot's control topic as well, naming the event's id
(``control_message(action, event_id)``), so a gateway that reads the latch and hears the topic obeys the
newest of the two (:class:`workers.gateway.control.ObeyedLatch`).
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Any

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from app.auth.models import ApiToken
from app.auth.service import Principal
from app.robots.gateway_bus import ESTOP, RELEASE, control_message
from app.robots.models import EstopEvent

LatchReader = Callable[[], Awaitable[dict[str, Any]]]
"""Reads a robot's latch as the control message of its latest event (``{"action", "event_id"}``)."""


async def record_event(session: AsyncSession, robot_id: int, action: str, principal: Principal) -> EstopEvent:
    """Add a stop or release of ``robot_id`` by ``principal`` to the log (flushed, not committed)."""
    if action not in (ESTOP, RELEASE):
        raise ValueError(f"unknown emergency stop action {action!r}")
    token = await session.get(ApiToken, principal.token_id)
    event = EstopEvent(
        robot_id=robot_id,
        action=action,
        token_id=principal.token_id,
        token_name="" if token is None else token.name,
        role=principal.role.value,
    )
    session.add(event)
    await session.flush()
    return event


async def latest_events(session: AsyncSession, robot_id: int, limit: int) -> list[EstopEvent]:
    """The robot's latest ``limit`` stops and releases, newest first."""
    rows = await session.scalars(
        select(EstopEvent).where(EstopEvent.robot_id == robot_id).order_by(EstopEvent.id.desc()).limit(limit)
    )
    return list(rows)


def latch_message(latest: EstopEvent | None) -> dict[str, Any]:
    """The latch as its latest event's control message; a robot never stopped is released (event 0)."""
    if latest is None:
        return control_message(RELEASE, 0)
    return control_message(latest.action, latest.id)


def stored_latch(sessionmaker: async_sessionmaker[AsyncSession], robot_id: int) -> LatchReader:
    """A :data:`LatchReader` of robot ``robot_id``'s latch, for its gateway."""

    async def read() -> dict[str, Any]:
        async with sessionmaker() as session:
            return latch_message(next(iter(await latest_events(session, robot_id, 1)), None))

    return read
