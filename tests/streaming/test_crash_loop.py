"""A frame whose handling kills the process that handles it (no ``except`` ever sees it) is counted when it is
delivered again, and dead-lettered after ``frame_max_attempts`` deliveries; the estimator process is
replaced each time, so the robot's frames behind it go on. Both modes (memory bus + SQLite, Redis + PostgreSQL):
a real estimator process killed by SIGKILL, and workers cancelled holding the frame (a worker process
killed, as the bus sees it)."""

from __future__ import annotations

import asyncio
import multiprocessing
import os
from concurrent.futures import Executor, ProcessPoolExecutor

import pytest

import workers.frames
import workers.pose
from app.core.transport import QueuedFrame
from sim.robot_client import WALL_TAG_SIZE_M, RobotClient
from tests.streaming.crash_estimator import POISON_CAPTURED_AT_S, estimate_or_die
from tests.streaming.stack import CAMERA, seed, serve, service_context, stored_seqs
from tests.streaming.test_poison_frames import _dead_letters, _until
from workers.frames import DIED, FrameWorker


def spawned_estimators(processes: int, name: str) -> Executor:
    """Estimator processes spawned as the worker's own are, running the estimator that dies on the poison frame.
    Not from multiprocessing's fork server: that server is one per process, and the IFC import's may already
    run with IfcOpenShell loaded, which an estimator process forked from it does not survive."""
    context = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(max(1, processes), mp_context=context, initializer=os.nice, initargs=(5,))


async def test_a_frame_that_kills_its_estimator_process_is_a_dead_letter_after_its_deliveries(
    deployment, wall_frames, monkeypatch: pytest.MonkeyPatch
) -> None:
    settings = deployment.model_copy(
        # Redelivered after longer than a spawned estimator takes to start, or a frame held by one still
        # starting would be reclaimed (and counted) while it runs.
        update={"pose_processes": 1, "frame_redeliver_after_s": 4.0, "frame_max_attempts": 2}
    )
    seeded = await seed(settings)
    robot_id = seeded.robot_ids[0]
    monkeypatch.setattr(workers.pose, "estimate", estimate_or_die)  # pickled by name: the child imports it
    monkeypatch.setattr(workers.frames, "estimator_pool", spawned_estimators)
    with spawned_estimators(1, "warm-up") as pool:  # the estimator's imports warm in the page cache
        pool.submit(int).result(timeout=120)
    with serve(settings) as server:
        robot = await RobotClient(
            server.url, robot_id, seeded.robot_tokens[0], CAMERA.to_json(), WALL_TAG_SIZE_M
        ).start()
        poison = await robot.send_frame(wall_frames[0][0], captured_at_s=POISON_CAPTURED_AT_S)
        await _until(lambda: robot.record.errors, 60.0)
        later = await robot.send_frame(wall_frames[1][0])  # a new estimator process takes the next frames
        await _until(lambda: later in robot.record.results, 60.0)
        await robot.close()
    [error] = robot.record.errors
    assert (error["code"], error["seq"], error["kind"]) == ("frame-failed", poison, "pose")
    assert "after 2 attempts" in error["detail"] and "BrokenProcessPool" in error["detail"]
    [letter] = await _dead_letters(settings)
    assert (letter.robot_id, letter.stream, letter.frame_seq, letter.attempts) == (robot_id, "pose", poison, 2)
    assert letter.error.startswith("BrokenProcessPool")  # the worker saw its estimator process die
    assert sorted(robot.record.results) == [later]
    assert await stored_seqs(settings, robot_id) == [later]


class HangingWorker(FrameWorker):
    """A pose worker whose every handling hangs until its task is cancelled: a worker process killed holding
    the frame, as the frame bus sees it (the frame taken, never acknowledged, no ``except`` reached)."""

    stream = "pose"

    def __init__(self, ctx) -> None:
        super().__init__(ctx, "doomed", processes=0, warm_up=int)
        self.handled: list[int] = []
        self.holding = asyncio.Event()
        self.told: list[tuple[int, str, str]] = []  # what the robot was told, published on its topic

    async def tell_robot(self, frame: QueuedFrame, code: str, detail: str) -> None:
        self.told.append((frame.seq, code, detail))
        await super().tell_robot(frame, code, detail)

    async def handle(self, frame: QueuedFrame) -> None:
        self.handled.append(frame.seq)
        self.holding.set()
        await asyncio.Event().wait()


async def test_a_frame_whose_worker_dies_each_time_is_a_dead_letter_after_its_deliveries(deployment) -> None:
    settings = deployment.model_copy(update={"frame_redeliver_after_s": 0.2, "frame_max_attempts": 2})
    robot_id = (await seed(settings)).robot_ids[0]
    async with service_context(settings) as ctx:
        await ctx.frame_bus.put(QueuedFrame("pose", robot_id, {"seq": 5, "captured_at_s": 1.0}, b"jpeg"))
        worker = HangingWorker(ctx)
        for _ in range(2):  # two workers take it in turn and die holding it
            dying = asyncio.create_task(worker._work())
            await asyncio.wait_for(worker.holding.wait(), 30.0)
            dying.cancel()
            await asyncio.gather(dying, return_exceptions=True)
            worker.holding.clear()
        deadline = asyncio.get_running_loop().time() + 30.0
        while not (reclaimed := (await worker.next_frames(0.0))[0]):  # the third delivery, once it is due
            assert asyncio.get_running_loop().time() < deadline, "the frame was not delivered again"
        [third] = reclaimed
        await worker.claim_again(third)  # given up, not handled
        assert await ctx.frame_bus.reclaim("pose", "after", idle_s=0.0) == []  # acknowledged: gone
    assert worker.handled == [5, 5]
    assert worker.told == [(5, "frame-failed", f"given up after 2 attempts: {DIED}")]
    [letter] = await _dead_letters(settings)
    assert (letter.robot_id, letter.frame_seq, letter.attempts, letter.error) == (robot_id, 5, 2, DIED)
