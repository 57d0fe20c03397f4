"""Training a task's detector from scratch (no downloaded weights), resumable.

Reproduce the shipped ``models/ppe-yolov8n.pt`` with ``models/train-ppe.sh`` (two runs of ``insitu detect
train``, 1.7 hours on two CPU cores; run it under ``nohup``): the seeded split of ``app.detection.dataset``,
YOLOv8n built from its architecture file, trained at 320 px, then fine-tuned at 480 px (``--from``), a time
budget instead of an epoch count. ``insitu detect train --task
TASK`` trains the registry's model of another task the same way, by default in the YOLOv3 family
(``yolov3-tinyu``, from the architecture file Ultralytics ships), on a YOLO ``data.yaml`` that is already
split (the synthetic data of ``sim.inspection_data``). A run that was stopped resumes from its ``last.pt``
checkpoint when started again with the same output folder; a finished one goes on from its last weights
for another time budget.
"""

from __future__ import annotations

import os
from pathlib import Path

from app.detection.dataset import split, write_split
from app.detection.detector import IMAGE_SIZE_PX

ARCHITECTURE = "yolov8n"


def train(
    data: Path,
    out_dir: Path,
    hours: float,
    *,
    architecture: str = ARCHITECTURE,
    name: str = "ppe",
    image_size_px: int = IMAGE_SIZE_PX,
    epochs: int | None = None,
    batch: int = 32,
    warmup_epochs: float = 3.0,
    initial: Path | None = None,
    lr0: float | None = None,
) -> Path:
    """Train (or resume) ``architecture`` under ``out_dir / name``; the best checkpoint's path. ``data`` is a
    split YOLO ``data.yaml``, or a dataset folder (``data.yaml``, ``images``, ``labels``) split here, seeded.
    A budget of a few epochs wants a smaller ``batch`` (more steps) and a shorter ``warmup_epochs`` (the
    learning rate ramps up over them: Ultralytics' default of 3 would be most of the run). ``initial``: the
    weights a new run starts from (fine-tuning, e.g. the shipped model at a larger image size) instead of the
    architecture's random ones. ``epochs``: that many epochs instead of the time budget (``hours`` is then
    ignored), e.g. to train two architectures alike. ``lr0``: AdamW at that initial learning rate, e.g. lower
    for a fine-tune that should not forget, instead of Ultralytics' ``auto`` choice (AdamW at 0.002 * 5 / (4 +
    classes) for runs this short, which ignores a given ``lr0``); the biases' warm-up starts at 0 as ``auto``'s."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    from ultralytics import YOLO

    last = out_dir / name / "weights" / "last.pt"
    if last.is_file() and not _finished(last):
        YOLO(str(last)).train(resume=True)
        return out_dir / name / "weights" / "best.pt"
    data_yaml = data if data.is_file() else write_split(split(data), out_dir / "split")
    # A finished run (its time budget spent) goes on from its last weights for another ``hours``.
    start = last if last.is_file() else initial
    model = YOLO(str(start)) if start is not None else YOLO(f"{architecture}.yaml")
    optimizer = {} if lr0 is None else {"optimizer": "AdamW", "lr0": lr0, "warmup_bias_lr": 0.0}
    model.train(
        data=str(data_yaml.resolve()),
        epochs=epochs or 300,
        time=None if epochs else hours,
        imgsz=image_size_px,
        batch=batch,
        workers=2,
        device="cpu",
        project=str(out_dir.resolve()),  # a relative project goes under Ultralytics' runs folder
        name=name,
        exist_ok=True,
        pretrained=start is not None,
        amp=False,
        plots=False,
        seed=0,
        deterministic=True,
        patience=1000,
        warmup_epochs=warmup_epochs,
        **optimizer,
    )
    return out_dir / name / "weights" / "best.pt"


def _finished(checkpoint: Path) -> bool:
    """Whether a run's ``last.pt`` is final: Ultralytics strips the optimizer when a run ends."""
    import torch

    return torch.load(checkpoint, map_location="cpu", weights_only=False).get("optimizer") is None
