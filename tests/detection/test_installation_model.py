"""The shipped installation model (YOLOv3-tiny, ``models/train-installation.sh``) on views of the simulated site
it never saw (another seed than its training data's): it finds the doors and windows, and the numbers of its
model card are what it scores."""

from __future__ import annotations

from pathlib import Path

import yaml

from app.detection.registry import load_registry, load_task_detector
from sim.inspection_data import SAMPLE_FLAT, write_dataset

UNSEEN_SEED = 21  # the flat's training views are seed 1's


def test_the_installation_model_finds_doors_and_windows_in_views_it_never_saw(tmp_path: Path) -> None:
    registry = load_registry()
    task = registry.task("installation")
    assert task.has_weights and task.model.architecture == "yolov3-tinyu"
    assert task.model.checkpoint.stat().st_size < 25e6
    data = write_dataset(tmp_path / "flat", task.classes, 30, seed=UNSEEN_SEED, ifc=SAMPLE_FLAT)
    config = yaml.safe_load(data.read_text())
    data.write_text(yaml.safe_dump({**config, "val": ["images/train", "images/val"]}))  # all 30 are unseen
    result = load_task_detector("installation", registry).evaluate(data)
    assert result["images"] == 30
    assert result["per_class"]["door"]["AP50"] >= 0.8 and result["per_class"]["window"]["AP50"] >= 0.8, result
