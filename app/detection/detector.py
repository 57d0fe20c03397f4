"""The worker-PPE detector: a YOLO model (Ultralytics) run on one frame at a time.

The shipped weights (``models/ppe-yolov8n.pt``, trained by ``app.detection.train``) find the four classes
of the shared PPE dataset: ``helmet``, ``no_helmet``, ``no_wear``, ``wear``. Nothing is downloaded: the
model is read from disk and Ultralytics runs offline. A ``Detector`` holds its model for its lifetime and
is not thread-safe: keep one per thread (or process).
"""

from __future__ import annotations

import os
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.core.problems import InputError
from app.vision.pipeline import decode_image

SHIPPED_WEIGHTS = Path(__file__).resolve().parents[2] / "models" / "ppe-yolov8n.pt"
IMAGE_SIZE_PX = 480  # what the shipped model was fine-tuned at (models/train-ppe.sh)
MIN_CONFIDENCE = 0.25


@dataclass(frozen=True)
class Box:
    """One object found in a frame: its class, the model's confidence, and its box in image pixels."""

    class_name: str
    confidence: float
    box_px: tuple[float, float, float, float]  # x1, y1, x2, y2

    def to_json(self) -> dict[str, Any]:
        return {"class_name": self.class_name, "confidence": self.confidence, "box_px": list(self.box_px)}


class Detector:
    """A YOLO model from ``weights`` (default: the shipped PPE model; a ``.pt`` or its ONNX export) with its
    confidence threshold, reporting only ``classes`` when given."""

    def __init__(
        self,
        weights: Path | None = None,
        min_confidence: float = MIN_CONFIDENCE,
        image_size_px: int = IMAGE_SIZE_PX,
        classes: Collection[str] | None = None,
    ) -> None:
        weights = weights or SHIPPED_WEIGHTS
        if not weights.is_file():
            raise InputError.at("Invalid detector", f"no weights at {weights}", "weights")
        if not 0.0 < min_confidence < 1.0:
            raise InputError.at("Invalid detector", "must be between 0 and 1", "min_confidence")
        os.environ.setdefault("YOLO_OFFLINE", "1")
        from ultralytics import YOLO

        try:
            self.model = YOLO(str(weights), task="detect")
            self.names: dict[int, str] = dict(self.model.names)
        except Exception as exc:  # torch's unpickling or ONNX's parsing: each raises its own kind
            raise InputError.at(
                "Invalid detector", f"{weights} is not a readable YOLO model: {exc}", "weights"
            ) from exc
        # Only these classes are reported (a task of a model shared by several reports some of its classes).
        self.class_ids = None if classes is None else [i for i, name in self.names.items() if name in set(classes)]
        self.weights = weights
        self.min_confidence = min_confidence
        self.image_size_px = image_size_px

    def detect(self, image: bytes | np.ndarray) -> list[Box]:
        """Every object found in ``image`` at or above the confidence threshold, most confident first."""
        return self.detect_batch([decode_image(image, gray=False)])[0]

    def detect_batch(self, frames: Sequence[np.ndarray]) -> list[list[Box]]:
        """Each decoded (BGR) frame's objects, as :meth:`detect` finds them, in one call of Ultralytics."""
        results = self.model.predict(
            list(frames), imgsz=self.image_size_px, conf=self.min_confidence, classes=self.class_ids, device="cpu",
            verbose=False,
        )  # fmt: skip
        return [self._boxes(result.boxes) for result in results]

    def _boxes(self, boxes: Any) -> list[Box]:
        found = [
            Box(self.names[int(c)], round(float(p), 4), tuple(round(float(v), 1) for v in xyxy))  # type: ignore[arg-type]
            for xyxy, p, c in zip(boxes.xyxy.tolist(), boxes.conf.tolist(), boxes.cls.tolist(), strict=True)
        ]
        return sorted(found, key=lambda b: -b.confidence)

    def evaluate(self, data_yaml: Path, batch: int = 16) -> dict[str, Any]:
        """Ultralytics' box metrics of this model on the ``val`` images of a YOLO ``data_yaml`` (plots off):
        mAP at IoU 0.5 and 0.5:0.95, per class and over all classes, and how many images were scored."""
        if not data_yaml.is_file():
            raise InputError.at("Invalid dataset", f"{data_yaml}: no such file", "data")
        scored: list[int] = []
        self.model.add_callback("on_val_end", lambda validator: scored.append(validator.seen))
        metrics = self.model.val(
            data=str(data_yaml),
            split="val",
            imgsz=self.image_size_px,
            batch=batch,
            device="cpu",
            plots=False,
            verbose=False,
        )
        self.model.callbacks["on_val_end"].pop()
        box = metrics.box
        per_class = {
            self.names[int(c)]: {"AP50": round(float(ap50), 4), "AP50_95": round(float(ap), 4)}
            for c, ap50, ap in zip(box.ap_class_index, box.ap50, box.ap, strict=True)
        }
        return {
            "mAP50": round(float(box.map50), 4),
            "mAP50_95": round(float(box.map), 4),
            "per_class": per_class,
            "images": scored[-1],
        }
