"""The shipped wall defects model (YOLOv3-tiny, ``models/train-wall-defects.sh``) on views of a simulated site it
never saw (another seed than its training data's): it finds wall cracks, as its model card says."""

from __future__ import annotations

from pathlib import Path

from app.detection.registry import load_registry
from tests.detection.conftest import evaluate_on_unseen_views

UNSEEN_SEED = 21  # the flat's training views are seed 11's
AP50_FLOOR = 0.5  # 0.92 here (30 views are few); the two-run model before the third run had 0.33


def test_the_wall_defects_model_finds_cracks_in_views_it_never_saw(tmp_path: Path) -> None:
    registry = load_registry()
    task = registry.task("wall_defects")
    assert task.has_weights and task.model.architecture == "yolov3-tinyu" and task.classes == ("wall_crack",)
    assert task.model.checkpoint.stat().st_size < 25e6
    result = evaluate_on_unseen_views("wall_defects", registry, tmp_path, 30, UNSEEN_SEED)
    assert result["images"] == 30
    assert result["per_class"]["wall_crack"]["AP50"] >= AP50_FLOOR, result
