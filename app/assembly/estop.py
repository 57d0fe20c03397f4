"""What an emergency stop does to assembly: the robot's pending and running runs are paused, so nothing
sends it on (a supervisor resumes each run, which sends the interrupted step again).

The robots domain owns the stop (``app.robots.gateway_views``) and calls this through its ``EstopReaction``
seam, wired by ``app.main``, so robots never imports assembly.
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession

from app.assembly.achiever import RunStatus
from app.assembly.models import AssemblyRun
from app.assembly.progress import publish_stored
from app.core.context import ServiceContext


async def pause_runs(ctx: ServiceContext, session: AsyncSession, robot_id: int) -> list[int]:
    """Pause ``robot_id``'s pending and running runs (committed, dashboards told); their ids."""
    active = (str(RunStatus.pending), str(RunStatus.running))
    runs = list(
        await session.scalars(
            select(AssemblyRun).where(AssemblyRun.robot_id == robot_id, AssemblyRun.status.in_(active))
        )
    )
    for run in runs:
        run.status, run.error = str(RunStatus.paused), "emergency stop"
    await session.commit()
    await publish_stored(ctx, session, runs, "paused")
    return [run.id for run in runs]
