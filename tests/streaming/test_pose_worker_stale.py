"""A frame that waited past the pose worker's latency budget (``workers.pose.STALE_AFTER_S``) before its
estimate began is answered as dropped, not estimated, where a newer frame of its robot is held by the worker
and the queue keeps only the newest frame; one still within it, a redelivered one, the newest of its robot, or
one of a deeper queue, is estimated."""

from __future__ import annotations

import time
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from app.core.settings import Settings
from app.core.transport import QueuedFrame
from tests.streaming.stack import CAMERA
from workers.frames import FRAMES_PROCESSED
from workers.pose import STALE_AFTER_S, EstimateJob, PoseWorker, estimate


def _job(stale_at_s: float | None, image: bytes) -> EstimateJob:
    camera = CAMERA.to_json()
    return EstimateJob(
        robot_id=1,
        full_detect_every=10,
        camera={k: camera[k] for k in ("K", "dist", "width", "height")},
        tag_size_m=0.16,
        bundles=(),
        T_base_camera=None,
        surveyed=(),
        captured_at_s=0.0,
        image=image,
        stale_at_s=stale_at_s,
    )


def test_a_stale_frame_is_not_estimated() -> None:
    received_at_s = time.time() - 2 * STALE_AFTER_S
    assert estimate(_job(received_at_s + STALE_AFTER_S, b"not an image")) == {"stale": True}  # not even decoded
    assert "error" in estimate(_job(None, b"not an image"))


def test_a_frame_within_its_budget_is_estimated() -> None:
    blank = np.full((CAMERA.height, CAMERA.width), 128, np.uint8)
    jpeg = cv2.imencode(".jpg", blank)[1].tobytes()
    body = estimate(_job(time.time() + 60.0, jpeg))
    assert body["tags"] == [] and "stale" not in body


class RecordingWorker(PoseWorker):
    """The pose worker on a thread, without a database: what it stores and publishes is recorded instead."""

    def __init__(self, settings: Settings, bus: AckRecorder) -> None:
        super().__init__(SimpleNamespace(settings=settings, frame_bus=bus), consumer="test")
        self.published: list[tuple[int, dict]] = []

    async def site_markers(self, site_id: int) -> tuple:
        return ((), ())

    async def stored_body(self, frame: QueuedFrame) -> None:
        return None

    async def store_and_publish(self, frame: QueuedFrame, store: object, body: dict) -> None:
        self.published.append((frame.seq, body))


class AckRecorder:
    """A frame bus that only records the frames acknowledged."""

    def __init__(self) -> None:
        self.acked: list[int] = []

    async def ack(self, frame: QueuedFrame) -> None:
        self.acked.append(frame.seq)


def _frame(seq: int, waited_s: float) -> QueuedFrame:
    camera = CAMERA.to_json()
    meta = {
        "seq": seq,
        "captured_at_s": 0.0,
        "received_at_s": time.time() - waited_s,
        "site_id": 1,
        "camera": camera,
        "tag_size_m": 0.16,
        "header": {},
    }
    return QueuedFrame(
        "pose", 1, meta, cv2.imencode(".jpg", np.full((960, 1280), 128, np.uint8))[1].tobytes(), f"d{seq}"
    )


@pytest.mark.parametrize(
    ("newer_held", "redelivered", "queue_per_robot", "dropped"),
    [
        (True, False, 1, True),  # superseded, past its budget: dropped
        (False, False, 1, False),  # nothing newer to answer the robot: estimated all the same
        (True, True, 1, False),  # a redelivered frame is always estimated
        (True, False, 64, False),  # a deep queue keeps every frame: estimated
    ],
)
async def test_a_stale_frame_is_dropped_only_when_a_newer_one_of_its_robot_is_held(
    tmp_path, newer_held: bool, redelivered: bool, queue_per_robot: int, dropped: bool
) -> None:
    settings = Settings(
        data_dir=tmp_path,
        database_url="",
        broker_url="memory://",
        pose_processes=0,
        frame_queue_per_robot=queue_per_robot,
    )
    bus = AckRecorder()
    worker = RecordingWorker(settings, bus)
    try:
        old, newer = _frame(5, waited_s=2 * STALE_AFTER_S), _frame(6, waited_s=0.0)
        worker.held = {old.delivery: old, **({newer.delivery: newer} if newer_held else {})}
        stale_before = FRAMES_PROCESSED.labels("pose", "stale")._value.get()
        await worker.attempt(old, redelivered=redelivered)
        if dropped:
            assert (bus.acked, worker.published) == ([5], [])
            assert FRAMES_PROCESSED.labels("pose", "stale")._value.get() - stale_before == 1
        else:
            assert [seq for seq, _ in worker.published] == [5] and worker.published[0][1]["tags"] == []
            assert FRAMES_PROCESSED.labels("pose", "stale")._value.get() == stale_before
    finally:
        worker.pool.shutdown()
