"""Run progress for dashboards: ``run_progress`` live events of stored runs, published on the broker.

The achiever worker tells what it does (started, each step done, completed, failed, paused by the gateway);
the API tells what supervisors do (pause, resume, abort, emergency stop). The database stays the truth:
an event that cannot be published is logged and dropped, never a reason to stop a run.
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from typing import Any

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession

from app.assembly.models import AssemblyRun, PlanStep
from app.assembly.plan_format import Instruction
from app.assembly.runs import instruction, progress_event
from app.core.context import ServiceContext
from app.live.topics import publish_live

log = logging.getLogger(__name__)

Publish = Callable[[dict[str, Any]], Awaitable[None]]


def publisher(ctx: ServiceContext) -> Publish:
    """Publishes run progress events on ``ctx``'s live topic, best effort."""

    async def publish(event: dict[str, Any]) -> None:
        try:
            await publish_live(ctx.broker, ctx.settings.key_prefix, event)
        except Exception:  # the broker away: dashboards miss it; the stored run does not
            log.warning("run %s: progress event %s not published", event["run_id"], event["change"], exc_info=True)

    return publish


async def plan_instructions(session: AsyncSession, plan_id: int) -> list[Instruction]:
    """The stored plan's instructions, in step order."""
    rows = await session.scalars(select(PlanStep).where(PlanStep.plan_id == plan_id).order_by(PlanStep.index))
    return [instruction(s.kind, s.frame, s.values) for s in rows]


async def stored_progress(session: AsyncSession, run: AssemblyRun, change: str) -> dict[str, Any]:
    """The progress event of ``run`` as stored, after ``change``."""
    steps = await plan_instructions(session, run.plan_id)
    return progress_event(run.id, run.robot_id, change, run.status, steps, run.last_completed_step, run.error)


async def publish_stored(ctx: ServiceContext, session: AsyncSession, runs: list[AssemblyRun], change: str) -> None:
    """Tell dashboards ``change`` of each of ``runs`` (committed rows)."""
    publish = publisher(ctx)
    for run in runs:
        await publish(await stored_progress(session, run, change))
