"""The detect worker: takes the frames of robots on a running inspection mission from the ``detect`` stream,
finds the workers' protective equipment in each (``app.detection.detector.Detector``), stores every box
found as a ``Detection`` exactly once, then sends the frame's boxes down the robot's stream (a ``detect``
result) and to the dashboards (a ``detection`` event), and only then acknowledges the frame.

A frame's ``detect`` result (a ``FrameResult``, unique per robot, sequence and kind) and its detections
(unique ``dedupe_key``: mission, robot, sequence, index) are inserted with ON CONFLICT DO NOTHING in one
transaction, so a frame redelivered after its worker died, boxes or none, stores nothing twice and is not
announced again. Where a detection is in the building (``position_building_m``) and which checklist item it
is about (``checklist_item_id``) belong to the inspection issue: both stay None here.

The detector runs off the event loop, in ``detect_processes`` spawned, niced processes (``workers.frames``)
whose model is loaded before the first frame is taken, or on one thread when that is 0.
"""

from __future__ import annotations

import asyncio
import functools
import os
import socket
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.ext.asyncio import AsyncSession

from app.core.context import ServiceContext
from app.core.problems import InputError
from app.core.transport import QueuedFrame
from app.detection.detector import Detector
from app.inspection.models import Detection
from workers.frames import FrameWorker, insert_for, insert_frame_result

STREAM = "detect"

# Per detector process (or thread): one detector per configuration (weights, minimum confidence).
_detectors: dict[tuple[str | None, float], Detector] = {}


def _detector(weights: str | None, min_confidence: float) -> Detector:
    if (weights, min_confidence) not in _detectors:
        import torch

        # One thread: the detector shares the host's cores with the API (and the pose estimators); torch's
        # default, a thread per core, would fight them for every core. In the thread mode (detect_processes
        # 0) this sets the API process's torch, which runs nothing else.
        torch.set_num_threads(1)
        _detectors[weights, min_confidence] = Detector(None if weights is None else Path(weights), min_confidence)
    return _detectors[weights, min_confidence]


def warm_up(weights: str | None, min_confidence: float) -> None:
    """Load the model and run it once on a blank image: both would otherwise hold the first frame for seconds."""
    _detector(weights, min_confidence).detect(np.zeros((64, 64, 3), np.uint8))


def detect(weights: str | None, min_confidence: float, image: bytes) -> dict[str, Any]:
    """``{"boxes": [box JSON, most confident first]}``, or ``{"error": message}`` for an image that cannot be used."""
    try:
        boxes = _detector(weights, min_confidence).detect(image)
    except InputError as exc:
        return {"error": str(exc)}
    return {"boxes": [box.to_json() for box in boxes]}


class DetectWorker(FrameWorker):
    stream = STREAM

    def __init__(self, ctx: ServiceContext, consumer: str) -> None:
        settings = ctx.settings
        weights = None if settings.detector_weights is None else str(settings.detector_weights)
        self.config = (weights, settings.detector_min_confidence)
        super().__init__(ctx, consumer, settings.detect_processes, functools.partial(warm_up, *self.config))

    async def handle(self, frame: QueuedFrame) -> None:
        """Detect, store once, publish, acknowledge. A frame that cannot be decoded is answered with an error
        and acknowledged; a store that fails (database away) leaves it unacknowledged for redelivery."""
        found = await asyncio.get_running_loop().run_in_executor(self.pool, detect, *self.config, frame.image)
        if "error" in found:
            await self.reject_image(frame, found["error"])
            return
        mission_id = frame.meta["mission_id"]
        body = {"mission_id": mission_id, "boxes": found["boxes"], "captured_at_s": frame.meta["captured_at_s"]}
        await self.store_and_publish(
            frame, lambda session: store_detections(session, frame, body, found["boxes"]), body
        )

    def event(self, frame: QueuedFrame, body: dict[str, Any]) -> dict[str, Any]:
        return {
            "type": "detection",
            "robot_id": frame.robot_id,
            "mission_id": body["mission_id"],
            "seq": frame.seq,
        } | body


def dedupe_key(frame: QueuedFrame, index: int) -> str:
    """What makes a detection unique: its mission, robot, frame and place among the frame's boxes."""
    return f"{frame.meta['mission_id']}:{frame.robot_id}:{frame.seq}:{index}"


async def store_detections(
    session: AsyncSession, frame: QueuedFrame, body: dict[str, Any], boxes: list[dict[str, Any]]
) -> bool:
    """The frame's ``detect`` result and each of its boxes as a ``Detection``, unless they are already there
    (a redelivered frame); whether they were new (also for a frame where nothing was found). Not committed."""
    if not await insert_frame_result(session, frame, body):
        return False
    if boxes:
        rows = [
            {
                "mission_id": frame.meta["mission_id"],
                "robot_id": frame.robot_id,
                "checklist_item_id": None,
                "frame_seq": frame.seq,
                "class_name": box["class_name"],
                "confidence": box["confidence"],
                "box_px": box["box_px"],
                "position_building_m": None,
                "dedupe_key": dedupe_key(frame, index),
            }
            for index, box in enumerate(boxes)
        ]
        insert = insert_for(session)(Detection).values(rows).on_conflict_do_nothing(index_elements=["dedupe_key"])
        await session.execute(insert)
    return True


async def run(ctx: ServiceContext) -> None:
    await DetectWorker(ctx, consumer=f"{socket.gethostname()}:{os.getpid()}:detect").run()
