"""The shipped wall defects model (YOLOv3-tiny, ``models/train-wall-defects.sh``) on views of a simulated site it
never saw (another seed than its training data's): it finds wall cracks, weakly, as its model card says."""

from __future__ import annotations

from pathlib import Path

import yaml

from app.detection.registry import load_registry, load_task_detector
from sim.inspection_data import SAMPLE_FLAT, write_dataset

UNSEEN_SEED = 21  # the flat's training views are seed 11's
AP50_FLOOR = 0.2  # well under the card's 0.361 on its val views (30 views are few), far over an untrained model's 0


def test_the_wall_defects_model_finds_cracks_in_views_it_never_saw(tmp_path: Path) -> None:
    registry = load_registry()
    task = registry.task("wall_defects")
    assert task.has_weights and task.model.architecture == "yolov3-tinyu" and task.classes == ("wall_crack",)
    assert task.model.checkpoint.stat().st_size < 25e6
    data = write_dataset(tmp_path / "flat", task.classes, 30, seed=UNSEEN_SEED, ifc=SAMPLE_FLAT)
    config = yaml.safe_load(data.read_text())
    data.write_text(yaml.safe_dump({**config, "val": ["images/train", "images/val"]}))  # all 30 are unseen
    result = load_task_detector("wall_defects", registry).evaluate(data)
    assert result["images"] == 30
    assert result["per_class"]["wall_crack"]["AP50"] >= AP50_FLOOR, result
