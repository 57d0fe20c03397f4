"""Training the worker-PPE detector from scratch (no downloaded weights), resumable.

Reproduce the shipped ``models/ppe-yolov8n.pt`` with ``insitu detect train`` (about 40 minutes on two
CPU cores; run it under ``nohup``): the seeded split of ``app.detection.dataset``, YOLOv8n built from its
architecture file, images at 320 px, a time budget instead of an epoch count. A run that was stopped
resumes from its ``last.pt`` checkpoint when started again with the same output folder.
"""

from __future__ import annotations

import os
from pathlib import Path

from app.detection.dataset import split, write_split
from app.detection.detector import IMAGE_SIZE_PX

ARCHITECTURE = "yolov8n.yaml"


def train(dataset_dir: Path, out_dir: Path, hours: float, epochs: int = 300, batch: int = 32) -> Path:
    """Train (or resume) under ``out_dir``; the best checkpoint's path."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    from ultralytics import YOLO

    last = out_dir / "ppe" / "weights" / "last.pt"
    if last.is_file():
        YOLO(str(last)).train(resume=True)
    else:
        data = write_split(split(dataset_dir), out_dir / "split")
        YOLO(ARCHITECTURE).train(
            data=str(data),
            epochs=epochs,
            time=hours,
            imgsz=IMAGE_SIZE_PX,
            batch=batch,
            workers=2,
            device="cpu",
            project=str(out_dir.resolve()),  # a relative project goes under Ultralytics' runs folder
            name="ppe",
            exist_ok=True,
            pretrained=False,
            amp=False,
            plots=False,
            seed=0,
            deterministic=True,
            patience=1000,
        )
    return out_dir / "ppe" / "weights" / "best.pt"
