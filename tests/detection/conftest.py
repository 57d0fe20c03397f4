"""Fixtures of the detection tests: the shared PPE dataset, read where it lies; a shipped task model scored on
views of the simulated site it never saw."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from app.detection.dataset import SHARED_DATASET
from app.detection.registry import Registry, load_task_detector
from sim.inspection_data import SAMPLE_FLAT, write_dataset
from tests.conftest import shared_data


@pytest.fixture
def ppe_dataset() -> Path:
    """The shared PPE dataset: a skip without it, a failure under INSITU_REQUIRE_SERVICES=1."""
    shared_data(SHARED_DATASET / "data.yaml", "the shared PPE dataset")
    return SHARED_DATASET


def evaluate_on_unseen_views(task: str, registry: Registry, out_dir: Path, views: int, seed: int) -> dict[str, Any]:
    """``insitu detect eval``'s result for ``task``'s model on ``views`` rendered views of the sample flat's
    simulated site (seed ``seed``, another than its training data's), every one of them scored."""
    data = write_dataset(out_dir / "flat", registry.task(task).classes, views, seed=seed, ifc=SAMPLE_FLAT)
    config = yaml.safe_load(data.read_text())
    data.write_text(yaml.safe_dump({**config, "val": ["images/train", "images/val"]}))  # all of them unseen
    return load_task_detector(task, registry).evaluate(data)
