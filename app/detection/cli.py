"""Detection commands: ``insitu detect train`` (reproduce the shipped PPE weights) and ``insitu detect image``."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.detection.dataset import SHARED_DATASET, VAL_FRACTION


def _train(args: argparse.Namespace) -> int:
    from app.detection.train import train

    best = train(Path(args.data), Path(args.out), args.hours)
    print(f"best weights: {best} (ship them as models/ppe-yolov8n.pt)")
    return 0


def _image(args: argparse.Namespace) -> int:
    from app.cli import emit_json
    from app.detection.detector import Detector

    detector = Detector(Path(args.weights) if args.weights else None, args.min_confidence)
    for path in args.images:
        if not Path(path).is_file():
            raise FileNotFoundError(f"{path}: no such file")
        boxes = detector.detect(Path(path).read_bytes())
        if args.json:
            emit_json({"image": path, "boxes": [b.to_json() for b in boxes]})
        else:
            found = ", ".join(f"{b.class_name} {b.confidence:.2f}" for b in boxes)
            print(f"{path}: {found or 'nothing'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    detect = sub.add_parser("detect", help="the worker-PPE detector: train it, run it on images")
    detect_sub = detect.add_subparsers(dest="detect_command", required=True, metavar="COMMAND")
    train = detect_sub.add_parser(
        "train", help=f"train from scratch on a seeded split ({VAL_FRACTION:.0%} val), resumable; long: use nohup"
    )
    train.add_argument("--data", default=str(SHARED_DATASET), help="YOLO dataset folder (data.yaml, images, labels)")
    train.add_argument("--out", default="var/train-ppe", help="output folder; a stopped run here resumes")
    train.add_argument("--hours", type=float, default=0.9, help="training time budget")
    train.set_defaults(handler=_train)
    image = detect_sub.add_parser("image", help="detect workers' PPE in JPEG/PNG images")
    image.add_argument("images", nargs="+")
    image.add_argument("--weights", help="YOLO weights (default: the shipped models/ppe-yolov8n.pt)")
    image.add_argument("--min-confidence", type=float, default=0.25)
    image.add_argument("--json", action="store_true", help="one JSON object per image")
    image.set_defaults(handler=_image)
