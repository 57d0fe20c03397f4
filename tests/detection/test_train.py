"""The training run's arguments to Ultralytics: its optimizer choice, and a lower learning rate on request."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import pytest
import ultralytics

from app.detection.train import train


class _Model:
    """Stands in for Ultralytics' YOLO: records the weights it starts from and its train arguments."""

    runs: ClassVar[list[tuple[str, dict]]] = []

    def __init__(self, weights: str) -> None:
        self.weights = weights

    def train(self, **kwargs) -> None:
        self.runs.append((self.weights, kwargs))


def test_lr0_trains_adamw_at_that_rate_with_the_biases_warm_up_from_zero_and_auto_otherwise(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(ultralytics, "YOLO", _Model)
    monkeypatch.setattr(_Model, "runs", [])
    data = tmp_path / "data.yaml"
    data.write_text("names: {0: door}\n")
    initial = Path("models/installation-yolov3-tinyu.pt")
    best = train(data, tmp_path / "a", 0.5, name="installation", initial=initial, lr0=0.0005, warmup_epochs=0.25)
    train(data, tmp_path / "b", 0.5, architecture="yolov3-tinyu", name="installation")
    assert best == tmp_path / "a" / "installation" / "weights" / "best.pt"
    (fine_tune, fine_args), (scratch, scratch_args) = _Model.runs
    assert (fine_tune, scratch) == (str(initial), "yolov3-tinyu.yaml")
    assert (fine_args["optimizer"], fine_args["lr0"], fine_args["warmup_bias_lr"]) == ("AdamW", 0.0005, 0.0)
    assert (fine_args["warmup_epochs"], fine_args["time"], fine_args["pretrained"]) == (0.25, 0.5, True)
    # Without lr0 Ultralytics' defaults stand: optimizer "auto" picks the optimizer and its rate.
    assert not {"optimizer", "lr0", "warmup_bias_lr"} & set(scratch_args)
    assert scratch_args["pretrained"] is False
