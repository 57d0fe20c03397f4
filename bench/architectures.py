"""Benchmark: detector architectures trained alike, compared on the same split (YOLOv8n against YOLOv3-tiny).

    nice -n 5 python -m bench.architectures --data DATA.yaml --image-size 320 --weights A.pt B.pt
        [--timed 48] [--threads 1 2] [--rounds 2]

``models/compare-architectures.sh`` trains them (from scratch, by ``models/train-installation.sh``: the same
split, image size, batch and number of epochs) and runs this on their best weights. Per checkpoint:

- ``architecture``, and how it was trained (``epochs``, ``image_size_px``, ``batch``: its own train arguments);
- ``mAP50``, ``mAP50_95`` and AP50 per class on the val images of ``--data`` at ``--image-size``
  (Ultralytics' val, as ``insitu detect eval`` scores a task's model);
- ``ms_per_image``: Ultralytics' per-frame ``predict`` from the JPEG (decode, letterbox, inference, NMS: the
  ``bench.detection`` pass) on the same ``--timed`` val frames, on 1 and 2 torch threads, wall milliseconds,
  the checkpoints taken in turn, their order swapped each round, so that all see the same load;
- ``parameters`` and ``checkpoint_mb``.

Prints one JSON object, with the load average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import yaml

from app.detection.cli import ultralytics_output_on_stderr
from app.detection.dataset import IMAGE_SUFFIXES
from app.detection.detector import MIN_CONFIDENCE, Detector
from bench.detection import ultralytics_pass


def val_images(data_yaml: Path) -> list[Path]:
    """The val images of a YOLO ``data.yaml`` (one folder or a list of them, relative to its ``path``)."""
    config = yaml.safe_load(data_yaml.read_text())
    root = Path(config.get("path") or data_yaml.parent)
    folders = config["val"] if isinstance(config["val"], list) else [config["val"]]
    return sorted(p for f in folders for p in (root / f).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def describe(weights: Path, data_yaml: Path, image_size_px: int) -> dict[str, Any]:
    """A checkpoint's architecture, training arguments, size and scores on ``data_yaml``'s val images."""
    detector = Detector(weights, MIN_CONFIDENCE, image_size_px)
    args = detector.model.ckpt.get("train_args", {})
    with ultralytics_output_on_stderr():
        scores = detector.evaluate(data_yaml)
    return {
        "weights": str(weights),
        "architecture": Path(str(args.get("model", "?"))).stem,
        "epochs": args.get("epochs"),
        "image_size_px": args.get("imgsz"),
        "batch": args.get("batch"),
        "mAP50": scores["mAP50"],
        "mAP50_95": scores["mAP50_95"],
        "AP50_per_class": {name: c["AP50"] for name, c in scores["per_class"].items()},
        "val_images": scores["images"],
        "parameters": sum(p.numel() for p in detector.model.model.parameters()),
        "checkpoint_mb": round(weights.stat().st_size / 1e6, 1),
    }


def ms_per_image(
    weights: list[Path], jpegs: list[bytes], image_size_px: int, threads: list[int], rounds: int
) -> dict[str, dict[str, float]]:
    """Per checkpoint and thread count, wall milliseconds of Ultralytics' predict per frame over ``rounds``."""
    spent = {(str(w), t): 0.0 for w in weights for t in threads}
    for w in weights:
        ultralytics_pass(str(w), jpegs[:4], threads[0], image_size_px)  # loads the model, sets up its predictor
    for r in range(rounds):
        for t in threads:
            for w in weights if r % 2 == 0 else weights[::-1]:
                spent[str(w), t] += ultralytics_pass(str(w), jpegs, t, image_size_px)
    frames = rounds * len(jpegs)
    return {str(w): {f"{t}_threads": round(1000 * spent[str(w), t] / frames, 1) for t in threads} for w in weights}


def main() -> None:
    os.environ.setdefault("YOLO_OFFLINE", "1")
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="YOLO data.yaml whose val images all are scored and timed")
    parser.add_argument("--weights", nargs="+", required=True, help="the checkpoints compared")
    parser.add_argument("--image-size", type=int, default=320, help="pixels, for every checkpoint alike")
    parser.add_argument("--timed", type=int, default=48, help="val images timed")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    weights, data = [Path(w) for w in args.weights], Path(args.data)
    load = [round(os.getloadavg()[0], 2)]
    models = [describe(w, data, args.image_size) for w in weights]
    jpegs = [p.read_bytes() for p in val_images(data)[: args.timed]]
    timing = ms_per_image(weights, jpegs, args.image_size, args.threads, args.rounds)
    load.append(round(os.getloadavg()[0], 2))
    for model in models:
        model["ms_per_image"] = timing[model["weights"]]
    result = {"data": str(data), "image_size_px": args.image_size, "timed_images": len(jpegs), "load_average": load}
    print(json.dumps({**result, "models": models}, indent=2))


if __name__ == "__main__":
    main()
