"""An achiever worker in a process of its own, for the crash tests: it claims the next run of the database
with a lease and drives it with the fake pose source and a gateway whose moves take wall time, writing every
command it sends (one JSON line, flushed) to a file, so a test can SIGKILL it mid-move and see what was sent.

``python -m tests.assembly.achiever_process DATABASE_URL SENT_LOG STALE_AFTER_S``
"""

from __future__ import annotations

import asyncio
import json
import os
import sys
import time

from app.core.database import create_engine, create_sessionmaker
from app.core.settings import Settings
from tests.assembly.achiever_fakes import T_BASE_BLOCK0, T_BASE_BUILDING, Clock, Gateway, Poses
from workers.achiever import RunDriver, RunLease, claim_run

MOVE_S = 0.4  # wall seconds a command takes: long enough to be killed in the middle of one


class SlowLoggedGateway(Gateway):
    """The fake gateway, but a command is done ``MOVE_S`` after it was sent; each one sent is logged."""

    def __init__(self, log_path: str) -> None:
        super().__init__()
        self.log = open(log_path, "a", encoding="utf-8")  # noqa: SIM115 - open for the process's life
        self.sent_at: dict[int, float] = {}

    def _new(self) -> int:
        kind, value = self.sent[-1]
        written = value.round(9).tolist() if kind == "move" else value
        self.log.write(json.dumps({"pid": os.getpid(), "kind": kind, "value": written}) + "\n")
        self.log.flush()
        os.fsync(self.log.fileno())
        command_id = super()._new()
        self.sent_at[command_id] = time.monotonic()
        return command_id

    def status(self, command_id: int) -> str:
        return "done" if time.monotonic() - self.sent_at[command_id] >= MOVE_S else "running"


async def main(database_url: str, log_path: str, stale_after_s: float) -> None:
    engine = create_engine(Settings(database_url=database_url))
    sessionmaker = create_sessionmaker(engine)
    lease = RunLease(RunLease.new_driver(), stale_after_s)
    while (claimed := await claim_run(sessionmaker, lease)) is None:
        await asyncio.sleep(0.05)
    clock = Clock()
    poses = Poses(clock)

    async def world() -> None:
        while True:
            clock.t += 0.05
            poses.see("block0", T_BASE_BLOCK0)
            poses.see("building", T_BASE_BUILDING)
            await asyncio.sleep(0.005)

    ticking = asyncio.create_task(world())
    await asyncio.sleep(0.02)
    driver = RunDriver(sessionmaker, claimed[0], poses, SlowLoggedGateway(log_path), clock, lease=lease)
    await driver.drive(tick_s=0.005, poll_s=0.05)
    ticking.cancel()
    await engine.dispose()


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], float(sys.argv[3])))
