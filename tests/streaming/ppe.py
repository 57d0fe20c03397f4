"""Real site photos of workers (the shared PPE dataset, read at test time, never copied into the repository), a
camera of their size for the robot's hello, and the detector settings of the detection tests."""

from __future__ import annotations

import shutil
from functools import lru_cache
from pathlib import Path
from typing import Any

import pytest
from PIL import Image

from app.core.settings import Settings
from app.detection.dataset import SHARED_DATASET
from app.detection.detector import IMAGE_SIZE_PX, SHIPPED_WEIGHTS, Detector
from app.detection.onnx_detector import cached_export
from app.inspection.models import InspectionMission
from tests.conftest import shared_data
from tests.streaming.stack import Seeded, seed, service_context

PPE_IMAGES = SHARED_DATASET / "images"
WIDTH, HEIGHT = 640, 480
PPE_CAMERA = {"K": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]], "dist": [0.0] * 5}
PPE_CAMERA |= {"width": WIDTH, "height": HEIGHT}
KEPT_BOXES = range(4, 30)  # where the threshold falls among the most confident boxes of the test's frames


def ppe_frames(count: int) -> list[bytes]:
    """The first ``count`` JPEGs of the dataset (by name) that are WIDTH x HEIGHT, as the robot sends them."""
    frames = []
    for path in sorted(shared_data(PPE_IMAGES, "the shared PPE dataset's images").glob("*.jpg")):
        with Image.open(path) as image:  # reads the header only
            size = image.size
        if size == (WIDTH, HEIGHT):
            frames.append(path.read_bytes())
            if len(frames) == count:
                return frames
    raise AssertionError(f"fewer than {count} {WIDTH}x{HEIGHT} images in {PPE_IMAGES}")


def with_detector(settings: Settings, tmp_path: Path, frames: list[bytes], **overrides: Any) -> Settings:
    """``settings`` with a snapshot of the shipped weights (the same model for the worker and the test, even if
    the shipped file is replaced meanwhile) and a confidence threshold that keeps some of the boxes found in
    ``frames``, in each of them, whatever the model's quality: these tests are about storing boxes, not about
    finding them. The threshold lies in the widest gap between the confidences, so that no box is near it."""
    weights = tmp_path / "ppe.pt"
    shutil.copyfile(SHIPPED_WEIGHTS, weights)
    cached_export(weights, IMAGE_SIZE_PX)  # the worker's ONNX export, made here the first time, not in its deadline
    detector = _one_thread(Detector(weights, min_confidence=0.001))
    per_frame = [[box.confidence for box in detector.detect(jpeg)] or [0.0] for jpeg in frames]
    found = sorted((c for confidences in per_frame for c in confidences), reverse=True)
    every_frame = min(max(confidences) for confidences in per_frame)  # kept, each frame keeps a box
    gaps = [
        (found[i - 1] - found[i], i)
        for i in KEPT_BOXES
        if i < len(found) and found[i - 1] > found[i] and found[i - 1] <= every_frame
    ]
    assert gaps, f"the model finds too few boxes even at 0.001: {found}"
    _, kept = max(gaps)
    threshold = (found[kept - 1] + found[kept]) / 2
    return settings.model_copy(update={"detector_weights": weights, "detector_min_confidence": threshold, **overrides})


async def seed_mission(settings: Settings, status: str) -> tuple[Seeded, int]:
    """The stream tests' site, robots and tokens, and an inspection mission of the first robot in ``status``."""
    seeded = await seed(settings)
    async with service_context(settings) as ctx, ctx.sessionmaker() as session:
        mission = InspectionMission(site_id=seeded.site_id, robot_id=seeded.robot_ids[0], name="level 2", status=status)
        session.add(mission)
        await session.commit()
        return seeded, mission.id


def _one_thread(detector: Detector) -> Detector:
    """Torch on one thread, as in the detect worker, so that both compute alike."""
    import torch

    torch.set_num_threads(1)
    return detector


def direct_boxes(settings: Settings, jpeg: bytes) -> list[dict[str, Any]]:
    """What the deployment's detector finds in the frame, asked directly."""
    detector = _direct_detector(settings.detector_weights, settings.detector_min_confidence)
    return [box.to_json() for box in detector.detect(jpeg)]


@lru_cache(maxsize=2)
def _direct_detector(weights: Path, min_confidence: float) -> Detector:
    """The deployment's detector, loaded once for a test's frames (a load costs about a second of CPU)."""
    return _one_thread(Detector(weights, min_confidence))


def assert_same_boxes(found: list[dict[str, Any]], expected: list[dict[str, Any]]) -> None:
    """The same boxes, in the same order (most confident first), equal within the detector's rounding."""
    assert [b["class_name"] for b in found] == [b["class_name"] for b in expected]
    for got, want in zip(found, expected, strict=True):
        assert got["confidence"] == pytest.approx(want["confidence"], abs=2e-4)
        assert got["box_px"] == pytest.approx(want["box_px"], abs=0.2)
