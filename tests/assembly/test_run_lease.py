"""One driver per assembly run: a claimed run carries its achiever worker's lease, beaten while it drives; a
second worker never drives it while the lease is fresh, takes it over once it went stale (the worker died,
SIGKILLed mid-move here), and re-sends the move in flight once, nothing before it."""

from __future__ import annotations

import asyncio
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select, update

from app.assembly.models import AssemblyRun, AssemblyStepRecord
from tests.assembly.achiever_fakes import PAPER_PLAN
from tests.assembly.test_achiever_runs import drive_until, fakes, make_run
from workers.achiever import LeaseLostError, RunDriver, RunLease, claim_run

REPO = Path(__file__).resolve().parents[2]


async def _run_row(app, run_id: int) -> AssemblyRun:
    async with app.state.sessionmaker() as session:
        return await session.get(AssemblyRun, run_id)


async def _records(app, run_id: int) -> list[int]:
    async with app.state.sessionmaker() as session:
        query = select(AssemblyStepRecord.step_index).where(AssemblyStepRecord.run_id == run_id)
        return sorted(await session.scalars(query))


async def test_two_live_achievers_drive_a_run_with_one_driver(app, client, tokens) -> None:
    run_id = await make_run(client, tokens)
    gateways = {}

    async def achiever(name: str) -> None:
        """A worker's loop: claim, drive what it claimed, until the run is over."""
        lease = RunLease(name, stale_after_s=5.0)
        clock, poses, gateways[name] = fakes()
        while (await _run_row(app, run_id)).status in ("pending", "running"):
            claimed = await claim_run(app.state.sessionmaker, lease)
            if claimed is None:
                await asyncio.sleep(0.002)
                continue
            driver = RunDriver(app.state.sessionmaker, claimed[0], poses, gateways[name], clock, lease=lease)
            await drive_until(driver, clock, poses)

    await asyncio.wait_for(asyncio.gather(achiever("a"), achiever("b")), 30)
    run = await _run_row(app, run_id)
    assert run.status == "completed" and await _records(app, run_id) == list(range(len(PAPER_PLAN)))
    assert sorted(len(gateway.sent) for gateway in gateways.values()) == [0, len(PAPER_PLAN)]
    assert len(gateways[run.driver].sent) == len(PAPER_PLAN)


async def test_a_driver_whose_run_was_taken_over_stops_sending(app, client, tokens) -> None:
    run_id = await make_run(client, tokens)
    lease = RunLease("stalled", stale_after_s=0.04)  # beats every 10 ms
    assert await claim_run(app.state.sessionmaker, lease) == (run_id, None)
    clock, poses, gateway = fakes()
    gateway.cycles = 10**9  # the first move never ends
    driver = RunDriver(app.state.sessionmaker, run_id, poses, gateway, clock, lease=lease)
    driving = asyncio.create_task(drive_until(driver, clock, poses))
    while not gateway.sent:
        await asyncio.sleep(0.001)
    async with app.state.sessionmaker() as session:  # what a second worker's takeover writes
        await session.execute(update(AssemblyRun).where(AssemblyRun.id == run_id).values(driver="taker"))
        await session.commit()
    with pytest.raises(LeaseLostError):
        await asyncio.wait_for(driving, 10)
    assert len(gateway.sent) == 1


def _sent(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []


def _achiever(settings, log: Path, stale_after_s: float) -> subprocess.Popen[bytes]:
    argv = [sys.executable, "-m", "tests.assembly.achiever_process", settings.resolved_database_url, str(log)]
    return subprocess.Popen([*argv, str(stale_after_s)], cwd=REPO)


async def test_an_achiever_killed_mid_move_leaves_the_run_to_another_that_resends_the_move_once(
    app, client, tokens, settings, tmp_path: Path
) -> None:
    run_id = await make_run(client, tokens)
    log = tmp_path / "sent.jsonl"
    stale_after_s = 1.0
    first = _achiever(settings, log, stale_after_s)
    second = None
    try:
        deadline = time.monotonic() + 60
        # Kill it with two steps stored and the third sent, in the middle of its move.
        while not (len(await _records(app, run_id)) == 2 and len(_sent(log)) == 3):
            assert time.monotonic() < deadline and first.poll() is None, _sent(log)
            await asyncio.sleep(0.01)
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        killed_with = await _records(app, run_id)
        second = _achiever(settings, log, stale_after_s)
        while (await _run_row(app, run_id)).status != "completed":
            assert time.monotonic() < deadline and second.poll() in (None, 0), _sent(log)
            await asyncio.sleep(0.05)
        second.wait(20)
    finally:
        for process in (first, second):
            if process is not None and process.poll() is None:
                process.kill()
                process.wait(10)
    sent = _sent(log)
    by_first = [s for s in sent if s["pid"] == first.pid]
    by_second = [s for s in sent if s["pid"] == second.pid]
    assert killed_with == [0, 1] and len(by_first) == 3
    # The second starts at the first step not stored: the move in flight is sent again, once; nothing before.
    assert len(by_second) == len(PAPER_PLAN) - 2 and by_second[0] == {**by_first[2], "pid": second.pid}
    assert await _records(app, run_id) == list(range(len(PAPER_PLAN)))
    async with app.state.sessionmaker() as session:
        records = await session.scalar(select(func.count()).where(AssemblyStepRecord.run_id == run_id))
    assert records == len(PAPER_PLAN)
