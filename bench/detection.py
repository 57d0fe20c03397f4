"""Detection benchmark: the shipped worker-PPE detector on the held-out split of the shared dataset.

    python -m bench.detection [--weights models/ppe-yolov8n.pt] [--json]

The split is ``app.detection.dataset``'s (seeded, by file), so the val images were never trained on.
Reports Ultralytics' box metrics on them (mAP at IoU 0.5 and 0.5:0.95, precision, recall, AP50 per class)
and the detector's time per image as the detection worker runs it (one torch thread, ``Detector.detect``
on the JPEG bytes: decode, letterbox, inference, non-maximum suppression).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from app.detection.dataset import SHARED_DATASET, split, write_split
from app.detection.detector import IMAGE_SIZE_PX, SHIPPED_WEIGHTS, Detector


def evaluate(weights: Path, dataset_dir: Path, timed_images: int = 100) -> dict[str, Any]:
    os.environ.setdefault("YOLO_OFFLINE", "1")
    import torch

    torch.set_num_threads(1)
    dataset = split(dataset_dir)
    detector = Detector(weights)
    with tempfile.TemporaryDirectory(prefix="insitu-detect-") as scratch:
        data = write_split(dataset, Path(scratch))
        metrics = detector.model.val(
            data=str(data), split="val", imgsz=IMAGE_SIZE_PX, batch=16, device="cpu", plots=False, verbose=False
        )
    box = metrics.box
    classes = zip(box.ap_class_index, box.ap50, strict=True)
    per_class = {detector.names[int(c)]: round(float(ap), 3) for c, ap in classes}
    images = [p.read_bytes() for p in dataset.val[:timed_images]]
    detector.detect(images[0])
    start = time.process_time()
    for image in images:
        detector.detect(image)
    ms_per_image = (time.process_time() - start) / len(images) * 1e3
    return {
        "val_images": len(dataset.val),
        "train_images": len(dataset.train),
        "map50": round(float(box.map50), 3),
        "map50_95": round(float(box.map), 3),
        "precision": round(float(box.mp), 3),
        "recall": round(float(box.mr), 3),
        "ap50_per_class": per_class,
        "cpu_ms_per_image": round(ms_per_image, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", default=str(SHIPPED_WEIGHTS))
    parser.add_argument("--data", default=str(SHARED_DATASET))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = evaluate(Path(args.weights), Path(args.data))
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
