"""The shipped installation model (YOLOv3-tiny, ``models/train-installation.sh``) on views of the simulated site
it never saw (another seed than its training data's): it finds the doors and windows, and the numbers of its
model card are what it scores."""

from __future__ import annotations

from pathlib import Path

import yaml

from app.detection.registry import Task, load_registry, load_task_detector
from sim.roi_data import write_roi_dataset
from tests.detection.conftest import evaluate_on_unseen_views

UNSEEN_SEED = 21  # the flat's training views are seed 1's


def test_the_installation_model_finds_doors_and_windows_in_views_it_never_saw(tmp_path: Path) -> None:
    registry = load_registry()
    task = registry.task("installation")
    assert task.has_weights and task.model.architecture == "yolov3-tinyu"
    assert task.model.checkpoint.stat().st_size < 25e6
    result = evaluate_on_unseen_views("installation", registry, tmp_path, 30, UNSEEN_SEED)
    assert result["images"] == 30
    assert result["per_class"]["door"]["AP50"] >= 0.8 and result["per_class"]["window"]["AP50"] >= 0.8, result


def test_the_roi_model_finds_switches_and_outlets_in_crops_of_views_it_never_saw(tmp_path: Path) -> None:
    """The installation task's ROI model (``models/train-installation-roi.sh``) on the crops a mission makes
    around the small items of 40 views of the flat (another seed than its training data's): it finds the
    switches and outlets the frame model does not (AP50 0 there)."""
    task = load_registry().task("installation")
    roi = task.roi_model
    assert roi is not None and roi.checkpoint is not None and roi.checkpoint.stat().st_size < 25e6
    data = write_roi_dataset(tmp_path / "roi", roi.classes, 40, roi.image_size_px, seed=UNSEEN_SEED)
    config = yaml.safe_load(data.read_text())
    data.write_text(yaml.safe_dump({**config, "val": ["images/train", "images/val"]}))  # all of them unseen
    result = load_task_detector(Task("installation", roi, roi.classes, task.min_confidence)).evaluate(data)
    assert result["images"] >= 30
    assert result["per_class"]["switch"]["AP50"] >= 0.8 and result["per_class"]["outlet"]["AP50"] >= 0.8, result
