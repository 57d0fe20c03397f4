"""Detection commands: the inspection tasks' detectors (``models/registry.yaml``) listed, trained, evaluated,
exported and run; ``insitu detect train`` alone reproduces the shipped PPE weights."""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator
from pathlib import Path

from app.core.problems import InputError
from app.detection.dataset import IMAGE_SUFFIXES, SHARED_DATASET, VAL_FRACTION, split
from app.detection.registry import REGISTRY_PATH, TASKS, load_registry, load_task_detector


@contextlib.contextmanager
def ultralytics_output_on_stderr() -> Iterator[None]:
    """Ultralytics logs and draws progress bars on stdout; a command's stdout is its result (``--json``)."""
    from ultralytics.utils import LOGGER

    handlers = [h for h in LOGGER.handlers if type(h) is logging.StreamHandler]
    streams = [h.setStream(sys.stderr) for h in handlers]
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        for handler, stream in zip(handlers, streams, strict=True):
            handler.setStream(stream)


def _train(args: argparse.Namespace) -> int:
    from app.detection.train import train

    task = load_registry(Path(args.registry)).task(args.task)
    architecture = args.arch or task.model.architecture
    if args.data is None and task.name != "ppe":
        raise InputError.at(
            "Invalid training", f"the {task.name} task needs --data DATA.yaml (insitu detect synth makes one)", "data"
        )
    data = Path(args.data or SHARED_DATASET)
    suffix = "" if architecture == task.model.architecture else f"-{architecture}"
    out = Path(args.out or f"var/train-{task.name}{suffix}")
    size = args.image_size or task.model.image_size_px
    best = train(
        data, out, args.hours, architecture=architecture, name=task.name, image_size_px=size,
        batch=args.batch, warmup_epochs=args.warmup_epochs, initial=args.initial, epochs=args.epochs,
        lr0=args.lr0,
    )  # fmt: skip
    print(f"best weights: {best} (copy them under models/ and set {task.model.name}'s checkpoint and card)")
    return 0


def _tasks(args: argparse.Namespace) -> int:
    from app.cli import emit_json

    tasks = [t.to_json() for t in load_registry(Path(args.registry)).tasks.values()]
    if args.json:
        emit_json({"tasks": tasks})
        return 0

    def model_line(m: dict) -> str:
        card = m["card"]
        weights = "weights present" if m["weights_present"] else "no weights" if m["checkpoint"] is None else "MISSING"
        numbers = f", mAP50 {card['mAP50']}, mAP50-95 {card['mAP50_95']}" if card else ""
        return f"{m['model']} ({m['architecture']}, {weights}{numbers}): {', '.join(m['classes'])}"

    for t in tasks:
        roi = f"; looks again with {model_line(t['roi_model'])}" if t["roi_model"] else ""
        print(f"{t['task']}: {model_line(t)}{roi}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from app.cli import emit_json

    detector = load_task_detector(args.task, load_registry(Path(args.registry)))
    with ultralytics_output_on_stderr():
        result = {"task": args.task, **detector.evaluate(Path(args.data))}
    if args.json:
        emit_json(result)
    else:
        print(f"{args.task}: mAP50 {result['mAP50']}, mAP50-95 {result['mAP50_95']} on {result['images']} images")
    return 0


def _calibration_images(task: str, folder: str | None) -> list[Path]:
    """The images an INT8 model is calibrated on: those under ``folder``, or for ppe the training split of the
    shared dataset (never its val images, on which the model is scored)."""
    if folder is None:
        if task != "ppe":
            raise InputError.at("Invalid export", f"the {task} task needs --calibration FOLDER", "calibration")
        return split(SHARED_DATASET).train
    images = sorted(p for p in Path(folder).rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise InputError.at("Invalid export", f"no images under {folder}", "calibration")
    return images


def _export(args: argparse.Namespace) -> int:
    """ONNX: into the export cache the detect worker reads (made once per checkpoint), and with ``--int8`` its
    INT8 model beside the checkpoint, which the worker then runs; other formats beside the checkpoint, as
    Ultralytics writes them."""
    detector = load_task_detector(args.task, load_registry(Path(args.registry)))
    onnx = args.format == "onnx" and detector.weights.suffix == ".pt"
    if args.int8 and not onnx:
        raise InputError.at("Invalid export", "--int8 quantizes the ONNX export of an Ultralytics .pt", "int8")
    with ultralytics_output_on_stderr():
        if onnx:
            from app.detection.onnx_detector import cached_export

            exported = cached_export(detector.weights, detector.image_size_px)
            if args.int8:
                from app.detection.quantize import calibration_sample, quantize

                images = calibration_sample(_calibration_images(args.task, args.calibration))
                exported = quantize(exported, detector.weights, images, detector.image_size_px)
        else:
            exported = detector.model.export(format=args.format, imgsz=detector.image_size_px, device="cpu")
    print(f"exported: {exported} (the detect worker runs it; or point the model's checkpoint at it)")
    return 0


def _synth(args: argparse.Namespace) -> int:
    from sim.inspection_data import write_dataset  # the simulator renders the data; the shell ties them

    task = load_registry(Path(args.registry)).task(args.task)
    data_yaml = write_dataset(Path(args.out), task.classes, args.images, seed=args.seed)
    print(f"dataset: {data_yaml}")
    return 0


def _image(args: argparse.Namespace) -> int:
    from app.cli import emit_json
    from app.detection.detector import Detector

    if args.task:
        detector = load_task_detector(args.task, load_registry(Path(args.registry)))
    else:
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


def _task_command(
    sub: argparse._SubParsersAction, name: str, help_text: str, *, required: bool = True, default: str | None = None
) -> argparse.ArgumentParser:
    """A sub-command about one task of the registry: ``--task`` and ``--registry``."""
    parser = sub.add_parser(name, help=help_text)
    parser.add_argument("--task", choices=TASKS, required=required, default=default)
    parser.add_argument("--registry", default=str(REGISTRY_PATH), help="the task registry (default: models/)")
    return parser


def register(sub: argparse._SubParsersAction) -> None:
    detect = sub.add_parser("detect", help="the inspection tasks' detectors: list, train, evaluate, export, run")
    detect_sub = detect.add_subparsers(dest="detect_command", required=True, metavar="COMMAND")
    tasks = detect_sub.add_parser("tasks", help="each task: its model, classes, weights present or not, card")
    tasks.add_argument("--registry", default=str(REGISTRY_PATH), help="the task registry (default: models/)")
    tasks.add_argument("--json", action="store_true")
    tasks.set_defaults(handler=_tasks)
    train = _task_command(
        detect_sub,
        "train",
        f"train a task's model from scratch, resumable; long: use nohup (ppe: a seeded {VAL_FRACTION:.0%} split)",
        required=False,
        default="ppe",
    )
    train.add_argument("--arch", help="Ultralytics architecture (default: the registry's, e.g. yolov3-tinyu)")
    train.add_argument("--data", help="a split YOLO data.yaml, or a dataset folder to split (ppe: the shared one)")
    train.add_argument("--out", help="output folder; a stopped run here resumes (default: var/train-TASK[-ARCH])")
    train.add_argument("--hours", type=float, default=0.9, help="training time budget")
    train.add_argument("--epochs", type=int, help="train this many epochs instead of --hours (architectures alike)")
    train.add_argument("--image-size", type=int, help="training image size in pixels (default: the registry's)")
    train.add_argument("--batch", type=int, default=32, help="images per optimizer step")
    train.add_argument("--warmup-epochs", type=float, default=3.0, help="epochs the learning rate ramps up over")
    train.add_argument("--lr0", type=float, help="AdamW at this initial learning rate (default: Ultralytics' auto)")
    train.add_argument(
        "--from", dest="initial", type=Path, help="weights a new run starts from (fine-tuning) instead of random ones"
    )
    train.set_defaults(handler=_train)
    evaluate = _task_command(detect_sub, "eval", "mAP of a task's detector on the val images of a YOLO data.yaml")
    evaluate.add_argument("--data", required=True, help="YOLO data.yaml with a val folder of images and labels")
    evaluate.add_argument("--json", action="store_true")
    evaluate.set_defaults(handler=_eval)
    export = _task_command(detect_sub, "export", "export a task's detector (Ultralytics export; pip install .[export])")
    export.add_argument("--format", default="onnx", choices=["onnx", "openvino", "torchscript"])
    export.add_argument(
        "--int8", action="store_true", help="also quantize the ONNX export to INT8 beside the checkpoint (the worker's)"
    )
    export.add_argument("--calibration", help="folder of images to calibrate --int8 on (ppe: its training split)")
    export.set_defaults(handler=_export)
    synth = _task_command(
        detect_sub, "synth", "render a synthetic YOLO dataset of the simulated site (installation, wall_defects)"
    )
    synth.add_argument("--out", required=True, help="dataset folder (images/, labels/, data.yaml)")
    synth.add_argument("--images", type=int, default=300)
    synth.add_argument("--seed", type=int, default=0)
    synth.set_defaults(handler=_synth)
    image = _task_command(
        detect_sub, "image", "detect in JPEG/PNG images (workers' PPE, or a --task's classes)", required=False
    )
    image.add_argument("images", nargs="+")
    image.add_argument("--weights", help="YOLO weights (default: the shipped models/ppe-yolov8n.pt)")
    image.add_argument("--min-confidence", type=float, default=0.25)
    image.add_argument("--json", action="store_true", help="one JSON object per image")
    image.set_defaults(handler=_image)
