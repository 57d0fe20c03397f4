"""The job worker: runs queued jobs (IFC import, calibration, plans, reports) one at a time."""

from __future__ import annotations

import os
import socket

from app.core.context import ServiceContext
from app.jobs.service import work_forever


async def run(ctx: ServiceContext) -> None:
    await work_forever(ctx.sessionmaker, worker=f"{socket.gethostname()}:{os.getpid()}:jobs")
