"""The worker-PPE detector with the shipped weights: its input checks, its command, and what it finds on
held-out images of the shared dataset (never trained on: the seeded split)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from app.core.problems import InputError
from app.detection.dataset import labelled_boxes, split
from app.detection.detector import SHIPPED_WEIGHTS, Detector
from tests.detection.test_dataset import DATASET, needs_dataset

# Measured with the shipped weights on these 60 images (0.66 and 0.86; deterministic on CPU), less a margin.
RECALL_AT_LEAST = 0.6
PRECISION_AT_LEAST = 0.8


@pytest.fixture(scope="module")
def detector() -> Detector:
    return Detector()


def test_missing_weights_and_bad_thresholds_are_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no weights"):
        Detector(tmp_path / "none.pt")
    with pytest.raises(InputError):
        Detector(SHIPPED_WEIGHTS, min_confidence=1.5)


def test_garbage_is_an_invalid_image(detector: Detector) -> None:
    with pytest.raises(InputError, match="not a JPEG or PNG"):
        detector.detect(b"not an image")
    assert detector.detect(np.full((240, 320), 128, np.uint8)) == []  # a grey wall: nobody there


@needs_dataset
def test_the_command_prints_the_boxes_as_json(capsys: pytest.CaptureFixture[str]) -> None:
    image = split(DATASET).val[0]
    assert main(["detect", "image", str(image), "--json", "--min-confidence", "0.05"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["image"] == str(image)
    assert all(b["class_name"] in {"helmet", "no_helmet", "no_wear", "wear"} for b in printed["boxes"])
    assert all(0.05 <= b["confidence"] <= 1 and len(b["box_px"]) == 4 for b in printed["boxes"])


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    inter = np.clip(np.minimum(a[2:], b[2:]) - np.maximum(a[:2], b[:2]), 0, None).prod()
    return float(inter / ((a[2:] - a[:2]).prod() + (b[2:] - b[:2]).prod() - inter))


def helmet_recall_precision(detector: Detector, images: list[Path]) -> tuple[float, float, int]:
    """Of the labelled helmets, the share found (IoU >= 0.5); of the helmet boxes found, the share that
    are labelled ones; and how many helmets are labelled."""
    found = matched = labelled = hits = 0
    for image in images:
        height, width = cv2.imread(str(image)).shape[:2]
        truth = [box for c, box in labelled_boxes(image, width, height) if c == 0]
        boxes = [np.array(b.box_px) for b in detector.detect(image.read_bytes()) if b.class_name == "helmet"]
        labelled += len(truth)
        hits += sum(any(_iou(t, b) >= 0.5 for b in boxes) for t in truth)
        found += len(boxes)
        matched += sum(any(_iou(t, b) >= 0.5 for t in truth) for b in boxes)
    return hits / max(labelled, 1), matched / max(found, 1), labelled


@needs_dataset
def test_helmets_on_held_out_images_are_found(detector: Detector) -> None:
    """The first 60 held-out images with the shipped model (``bench/detection.py`` measures the whole split)."""
    recall, precision, labelled = helmet_recall_precision(detector, split(DATASET).val[:60])
    assert labelled > 50
    assert recall >= RECALL_AT_LEAST and precision >= PRECISION_AT_LEAST
