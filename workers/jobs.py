"""The job worker: runs queued jobs (today: intrinsic camera calibration) one at a time."""

from __future__ import annotations

import os
import socket

from app.core.context import ServiceContext
from app.jobs.service import work_forever


async def run(ctx: ServiceContext) -> None:
    worker = f"{socket.gethostname()}:{os.getpid()}:jobs"
    await work_forever(ctx.sessionmaker, worker, stale_after_s=ctx.settings.job_stale_after_s)
