"""The worker-PPE detector with the shipped weights: its input checks, its command, and what it finds on
held-out images of the shared dataset (never trained on: the seeded split)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.problems import InputError
from app.detection.dataset import split
from app.detection.detector import SHIPPED_WEIGHTS, Detector
from tests.detection.test_dataset import DATASET, needs_dataset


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
