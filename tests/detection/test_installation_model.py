"""The shipped installation model (YOLOv3-tiny, ``models/train-installation.sh``) on views of the simulated site
it never saw (another seed than its training data's): it finds the doors and windows, and the numbers of its
model card are what it scores."""

from __future__ import annotations

from pathlib import Path

from app.detection.registry import load_registry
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
