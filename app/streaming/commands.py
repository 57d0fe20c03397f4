"""Robot commands that outlive the robot's connection: stored, delivered down its stream, acknowledged.

A command is stored ``queued``. The API process that holds the robot's stream sends it (now, or when the
robot next connects) and marks it ``sent`` with a conditional UPDATE, so that of two senders (two API
processes, or two streams of one robot) only one does; the robot's ``command_ack`` marks it ``acked``. A
command sent but not acknowledged is sent again when the stream opens again (at least once: the robot acts
on each id once), unless it was sent after that stream opened (down another stream still open then). Past
``expires_at`` a command that was not acknowledged is ``expired`` and never sent (a goal an hour old is a
danger, not a wish). A stop voids every command of the robot given before it, and
goes first among the ones waiting.
"""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.engine import CursorResult
from sqlalchemy.ext.asyncio import AsyncSession
from sqlalchemy.sql.elements import ColumnElement

from app.core.models import utcnow
from app.robots.models import RobotCommand

QUEUED, SENT, ACKED, EXPIRED = "queued", "sent", "acked", "expired"
_UNACKED = (QUEUED, SENT)


async def _update(session: AsyncSession, *where: ColumnElement[bool], **values: Any) -> int:
    """Rows changed by one conditional UPDATE of robot_commands (not committed)."""
    result: CursorResult[Any] = await session.execute(  # type: ignore[assignment]
        update(RobotCommand).where(*where).values(**values).execution_options(synchronize_session=False)
    )
    return result.rowcount


async def store(session: AsyncSession, robot_id: int, body: dict[str, Any], expires_in_s: float) -> RobotCommand:
    """Keep ``body`` (a checked ``protocol.Command``) for the robot, ``queued``; a stop voids the robot's
    earlier commands that were not acknowledged. Its ``created_at`` and ``expires_at`` are read from one clock
    reading, so a command lives exactly ``expires_in_s``. Committed."""
    now = utcnow()
    expires_at = now + timedelta(seconds=expires_in_s)
    command = RobotCommand(robot_id=robot_id, body=body, status=QUEUED, created_at=now, expires_at=expires_at)
    session.add(command)
    await session.flush()
    if body["command"] == "stop":
        await _update(
            session,
            RobotCommand.robot_id == robot_id,
            RobotCommand.id < command.id,
            RobotCommand.status.in_(_UNACKED),
            status=EXPIRED,
        )
    await session.commit()
    return command


async def expire_overdue(session: AsyncSession, robot_id: int, now: datetime) -> None:
    """Mark the robot's unacknowledged commands past their expiry ``expired`` (not committed)."""
    await _update(
        session,
        RobotCommand.robot_id == robot_id,
        RobotCommand.status.in_(_UNACKED),
        RobotCommand.expires_at <= now,
        status=EXPIRED,
    )


async def waiting(session: AsyncSession, robot_id: int, opened_at: datetime | None = None) -> list[RobotCommand]:
    """The robot's commands to send when its stream opens (at ``opened_at``): unacknowledged and still valid,
    stops first, then in the order given. A command ``sent`` at or after ``opened_at`` went down another of the
    robot's streams that was open then (a stale connection on another API process), not one that dropped
    before this one: it is not sent again here. Overdue ones are marked expired on the way (committed)."""
    now = utcnow()
    await expire_overdue(session, robot_id, now)
    await session.commit()
    rows = await session.scalars(
        select(RobotCommand).where(RobotCommand.robot_id == robot_id, RobotCommand.status.in_(_UNACKED))
    )
    dropped = [c for c in rows if opened_at is None or c.sent_at is None or c.sent_at < opened_at]
    return sorted(dropped, key=lambda c: (c.body["command"] != "stop", c.id))


async def recent(session: AsyncSession, robot_id: int, limit: int) -> list[RobotCommand]:
    """The robot's latest ``limit`` commands, newest first, overdue ones marked expired (committed)."""
    await expire_overdue(session, robot_id, utcnow())
    await session.commit()
    query = select(RobotCommand).where(RobotCommand.robot_id == robot_id).order_by(RobotCommand.id.desc())
    return list(await session.scalars(query.limit(limit)))


async def claim(session: AsyncSession, command_id: int, seen_status: str, seen_sent_at: datetime | None) -> bool:
    """Mark the command ``sent`` now, only if it is still as this sender saw it (status and send time) and
    not expired: True for the one sender that may send it. Committed."""
    now = utcnow()
    claimed = await _update(
        session,
        RobotCommand.id == command_id,
        RobotCommand.status == seen_status,
        RobotCommand.sent_at.is_not_distinct_from(seen_sent_at),
        RobotCommand.expires_at > now,
        status=SENT,
        sent_at=now,
    )
    await session.commit()
    return claimed == 1


async def acknowledge(session: AsyncSession, robot_id: int, command_id: int) -> bool:
    """The robot has command ``command_id``: ``acked`` (again, for a repeated ack); False when no command
    of this robot with that id was ever sent. Committed."""
    acked = await _update(
        session,
        RobotCommand.id == command_id,
        RobotCommand.robot_id == robot_id,
        RobotCommand.sent_at.is_not(None),
        status=ACKED,
        acked_at=func.coalesce(RobotCommand.acked_at, utcnow()),
    )
    await session.commit()
    return acked == 1
