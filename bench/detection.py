"""Detection benchmark: the shipped worker-PPE detector on the held-out split of the shared dataset, as
Ultralytics runs it and as the detect worker runs it (its ONNX export on ONNX Runtime, frames batched).

    nice -n 10 python -m bench.detection [--weights models/ppe-yolov8n.pt] [--batch 8] [--timed 96]
        [--threads 1 2] [--cores 2] [--rounds 2] [--float-too] [--speed-only] [--json]

The split is ``app.detection.dataset``'s (seeded, by file), so the val images were never trained on.

- ``ultralytics_val``: Ultralytics' own box metrics (``model.val``: mAP at IoU 0.5 and 0.5:0.95, precision,
  recall, AP50 per class), the numbers of the model card.
- ``map``: mAP of each path's boxes on every val image (threshold 0.001, scored alike: Ultralytics' matching
  and ``ap_per_class``): Ultralytics' per-frame ``predict`` on the ``.pt`` against the worker's path
  (``workers.detect.detect`` on batches of ``--batch`` frames: the INT8 model where the checkpoint has one, as
  the shipped PPE model does, ``worker_model`` says which). Equal mAP says the speed costs no accuracy.
- ``speed``: frames per second of each on the same ``--timed`` val JPEGs at the worker's threshold, from the
  JPEG bytes (decode, letterbox, inference, NMS), on ``--threads`` threads each (torch's and ONNX Runtime's;
  the worker runs one per process), interleaved batch by batch so that both see the same load: CPU time
  (``process_time``, fair on a shared machine at one thread) and wall time (frames per second proper), with
  the load average before and after.
- ``cores`` (``--cores N``): the same cores for both, each as it is run: Ultralytics' ``predict`` one frame at a
  time (as its docs show) on N torch threads, against the detect worker itself (``workers.detect.DetectWorker``:
  its N spawned, niced detector processes of one ONNX Runtime thread each, its ``Batcher`` putting the frames
  that arrive while the detectors are busy into batches of up to ``BATCH_FRAMES``, its ``in_flight``
  take-and-handle loops, here fed from the list of frames instead of the broker, nothing stored); Ultralytics
  in a process niced as the detector processes are; both pinned to the same N cores. Both take the same
  ``--timed`` JPEGs as a stream (a backlog of several robots' frames), in ``--rounds`` interleaved rounds (the
  order swapped each round) so that both see the same load: wall-clock frames per second, per round and over
  all, the load average before and after. ``--cores`` alone skips the thread-for-thread ``speed`` unless
  ``--threads`` is given too.
- ``--float-too``: the worker is measured on its float model as well (the checkpoint's ONNX export, where the
  worker runs its INT8 model by default): its mAP beside the others', and in ``cores`` a third side interleaved
  with the two (``worker_float``).
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import json
import os
import shutil
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from app.detection.cli import ultralytics_output_on_stderr
from app.detection.dataset import SHARED_DATASET, labelled_boxes, split, write_split
from app.detection.detector import IMAGE_SIZE_PX, MIN_CONFIDENCE, SHIPPED_WEIGHTS, Box, Detector
from app.detection.onnx_detector import runnable_model
from app.vision.pipeline import decode_image

EVAL_CONFIDENCE = 0.001  # Ultralytics val's: the whole precision-recall curve
IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)


def _iou(truth: np.ndarray, found: np.ndarray) -> np.ndarray:
    """IoU of each true box (rows) with each found box (columns), x1 y1 x2 y2."""
    top_left = np.maximum(truth[:, None, :2], found[None, :, :2])
    bottom_right = np.minimum(truth[:, None, 2:], found[None, :, 2:])
    inter = np.clip(bottom_right - top_left, 0, None).prod(axis=2)
    area = lambda b: (b[:, 2:] - b[:, :2]).prod(axis=1)  # noqa: E731
    return inter / (area(truth)[:, None] + area(found)[None, :] - inter)


def _correct(truth: list[tuple[int, np.ndarray]], found: list[Box], names: dict[int, str]) -> np.ndarray:
    """Which found boxes (most confident first) match a true box of their class at each IoU threshold, each true
    box matched once: Ultralytics' ``match_predictions``."""
    correct = np.zeros((len(found), len(IOU_THRESHOLDS)), bool)
    if not truth or not found:
        return correct
    ids = {name: i for i, name in names.items()}
    same_class = np.array([c for c, _ in truth])[:, None] == np.array([ids[b.class_name] for b in found])
    iou = _iou(np.array([box for _, box in truth]), np.array([b.box_px for b in found])) * same_class
    matched = np.zeros((len(truth), len(IOU_THRESHOLDS)), bool)
    for j in np.flatnonzero((iou >= IOU_THRESHOLDS.min()).any(axis=0)):
        available = np.where(matched, 0, iou[:, j, None])
        k = available.argmax(axis=0)
        correct[j] = available[k, range(len(IOU_THRESHOLDS))] >= IOU_THRESHOLDS
        matched[k, range(len(IOU_THRESHOLDS))] |= correct[j]
    return correct


def mean_average_precision(images: list[Path], found: list[list[Box]], names: dict[int, str]) -> dict[str, float]:
    """mAP at IoU 0.5 and 0.5:0.95 of the boxes ``found`` in each image against its labels."""
    from ultralytics.utils.metrics import ap_per_class

    correct, confidence, classes, true_classes = [], [], [], []
    ids = {name: i for i, name in names.items()}
    for image, boxes in zip(images, found, strict=True):
        height, width = decode_image(image.read_bytes(), gray=False).shape[:2]
        truth = labelled_boxes(image, width, height)
        boxes = sorted(boxes, key=lambda b: -b.confidence)
        correct.append(_correct(truth, boxes, names))
        confidence += [b.confidence for b in boxes]
        classes += [ids[b.class_name] for b in boxes]
        true_classes += [c for c, _ in truth]
    ap = ap_per_class(np.concatenate(correct), np.array(confidence), np.array(classes), np.array(true_classes))[5]
    return {"map50": round(float(ap[:, 0].mean()), 4), "map50_95": round(float(ap.mean()), 4)}


def ultralytics_val(detector: Detector, dataset_dir: Path) -> dict[str, Any]:
    """Ultralytics' own box metrics on the held-out split (the model card's)."""
    with tempfile.TemporaryDirectory(prefix="insitu-detect-") as scratch:
        data = write_split(split(dataset_dir), Path(scratch))
        metrics = detector.model.val(
            data=str(data), split="val", imgsz=IMAGE_SIZE_PX, batch=16, device="cpu", plots=False, verbose=False
        )
    box = metrics.box
    per_class = {
        detector.names[int(c)]: round(float(ap), 3) for c, ap in zip(box.ap_class_index, box.ap50, strict=True)
    }
    return {
        "map50": round(float(box.map50), 3),
        "map50_95": round(float(box.map), 3),
        "precision": round(float(box.mp), 3),
        "recall": round(float(box.mr), 3),
        "ap50_per_class": per_class,
    }


def _batches(items: list, size: int) -> list[list]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def _box(json_box: dict[str, Any]) -> Box:
    return Box(json_box["class_name"], json_box["confidence"], tuple(json_box["box_px"]))


def speed(weights: Path, jpegs: list[bytes], batch: int, threads: int, rounds: int = 2) -> dict[str, Any]:
    """Frames per second of Ultralytics' per-frame predict and of the worker's batches on ``jpegs``, at the
    worker's threshold, both on ``threads`` threads, interleaved batch by batch, ``rounds`` times over."""
    import cv2
    import torch

    from workers.detect import detect

    torch.set_num_threads(threads)
    cv2.setNumThreads(1)  # decoding and letterboxing alike on both sides
    ultralytics = Detector(weights, MIN_CONFIDENCE)
    clocks = {"cpu": time.process_time, "wall": time.perf_counter}
    spent = {(side, clock): 0.0 for side in ("ultralytics", "worker") for clock in clocks}
    ultralytics.detect(jpegs[0])  # warm-up: the first frames of each are slower
    detect(str(weights), MIN_CONFIDENCE, jpegs[:batch], threads)
    load = [round(os.getloadavg()[0], 1)]
    for _ in range(rounds):
        for chunk in _batches(jpegs, batch):
            for side, run in (
                ("ultralytics", lambda c: [ultralytics.detect(j) for j in c]),
                ("worker", lambda c: detect(str(weights), MIN_CONFIDENCE, c, threads)),
            ):
                start = {name: clock() for name, clock in clocks.items()}
                run(chunk)
                for name, clock in clocks.items():
                    spent[side, name] += clock() - start[name]
    load.append(round(os.getloadavg()[0], 1))
    frames = rounds * len(jpegs)
    result: dict[str, Any] = {"frames": frames, "batch": batch, "threads": threads, "load_average": load}
    for name in clocks:
        fps = {side: frames / spent[side, name] for side in ("ultralytics", "worker")}
        result[name] = {
            "ultralytics_fps": round(fps["ultralytics"], 1),
            "worker_fps": round(fps["worker"], 1),
            "ratio": round(fps["worker"] / fps["ultralytics"], 2),
        }
    return result


def _detect_worker(weights: Path, processes: int) -> Any:
    """The detect worker as deployed with ``processes`` detector processes, its model at the worker's threshold;
    only its pool and batcher are used (no broker, no database)."""
    from app.core.settings import Settings
    from workers.detect import DetectWorker

    settings = Settings(detect_processes=processes, detector_weights=weights, detector_min_confidence=MIN_CONFIDENCE)
    return DetectWorker(SimpleNamespace(settings=settings), consumer="bench")  # type: ignore[arg-type]


async def _warm_up(worker: Any) -> None:
    """What the worker does before it takes the first frame: its model loaded in every detector process."""
    loop = asyncio.get_running_loop()
    await asyncio.gather(*(loop.run_in_executor(worker.pool, worker.warm_up) for _ in range(worker.in_flight)))


def _worker_pass(worker: Any, jpegs: list[bytes]) -> float:
    return asyncio.run(_through_worker(worker, jpegs))


async def _through_worker(worker: Any, jpegs: list[bytes]) -> float:
    """Wall seconds for the worker to find the boxes of every frame of ``jpegs``, taken from the stream by its
    ``in_flight`` loops, each frame handed to its batcher as a frame off the broker is."""
    frames = iter(jpegs)

    async def take_and_handle() -> None:
        for jpeg in frames:
            found = await worker.batcher.submit(jpeg)
            if "boxes" not in found:
                raise RuntimeError(f"the worker could not use a frame: {found}")

    start = time.perf_counter()
    await asyncio.gather(*(take_and_handle() for _ in range(worker.in_flight)))
    return time.perf_counter() - start


# Per Ultralytics process of ``cores_speed``: its model, loaded once.
_predictors: dict[tuple[str, int, int], Detector] = {}


def ultralytics_pass(weights: str, jpegs: list[bytes], threads: int, image_size_px: int = IMAGE_SIZE_PX) -> float:
    """Wall seconds Ultralytics' predict takes to find the boxes of ``jpegs`` one frame after another, on
    ``threads`` torch threads (and OpenCV's, as out of the box on that many cores); run in its own process."""
    import cv2
    import torch

    torch.set_num_threads(threads)
    cv2.setNumThreads(threads)
    if (weights, threads, image_size_px) not in _predictors:
        _predictors[weights, threads, image_size_px] = Detector(Path(weights), MIN_CONFIDENCE, image_size_px)
    detector = _predictors[weights, threads, image_size_px]
    start = time.perf_counter()
    for jpeg in jpegs:
        detector.detect(jpeg)
    return time.perf_counter() - start


def cores_speed(
    weights: Path, jpegs: list[bytes], cores: int, rounds: int = 2, float_weights: Path | None = None
) -> dict[str, Any]:
    """Frames per second (wall clock) on the same ``cores`` cores of Ultralytics' per-frame predict on that many
    torch threads and of the detect worker with that many one-thread detector processes (and, given
    ``float_weights``, of the worker on that checkpoint's float model), on the stream ``jpegs``, ``rounds``
    interleaved rounds. Ultralytics runs in a process of its own niced as the worker's detector processes are
    (``workers.frames.estimator_pool``), so that on a loaded machine all get the same share of the cores; this
    process only hands out the frames."""
    from workers.detect import BATCH_FRAMES
    from workers.frames import estimator_pool

    allowed = sorted(os.sched_getaffinity(0))
    if not 1 <= cores <= len(allowed):
        raise ValueError(f"--cores {cores}: this process may run on {len(allowed)} cores")
    os.sched_setaffinity(0, allowed[:cores])  # the processes spawned below inherit it
    predictor = estimator_pool(1, "ultralytics")
    workers = {"worker": _detect_worker(weights, cores)}
    if float_weights is not None:
        workers["worker_float"] = _detect_worker(float_weights, cores)
    try:
        warm = jpegs[: BATCH_FRAMES * cores]  # a real batch in every detector process, and Ultralytics alike
        predictor.submit(ultralytics_pass, str(weights), warm, cores).result()
        for worker in workers.values():
            asyncio.run(_warm_up(worker))
            asyncio.run(_through_worker(worker, warm))
        sides = {"ultralytics": lambda: predictor.submit(ultralytics_pass, str(weights), jpegs, cores).result()}
        sides |= {name: functools.partial(_worker_pass, worker, jpegs) for name, worker in workers.items()}
        fps: dict[str, list[float]] = {side: [] for side in sides}
        load = [round(os.getloadavg()[0], 1)]
        for i in range(rounds):
            for side in sides if i % 2 == 0 else reversed(sides):
                fps[side].append(len(jpegs) / sides[side]())
        load.append(round(os.getloadavg()[0], 1))
    finally:
        for worker in workers.values():
            worker.pool.shutdown(wait=True, cancel_futures=True)
        predictor.shutdown(wait=True, cancel_futures=True)
        os.sched_setaffinity(0, allowed)
    overall = {side: len(fps[side]) / sum(1 / f for f in fps[side]) for side in fps}  # all frames / all time
    result: dict[str, Any] = {
        "cores": cores,
        "frames": rounds * len(jpegs),
        "ultralytics": f"predict one frame at a time, {cores} torch threads",
        "worker": f"{cores} detector processes x 1 ONNX Runtime thread, batches of up to {BATCH_FRAMES}",
        "worker_model": runnable_model(weights, IMAGE_SIZE_PX).name,
        "load_average": load,
    }
    for side in sides:
        result[f"{side}_fps"] = round(overall[side], 1)
    for side in workers:
        result["ratio" if side == "worker" else f"{side}_ratio"] = round(overall[side] / overall["ultralytics"], 2)
    return result | {"per_round_fps": {side: [round(f, 1) for f in fps[side]] for side in fps}}


def _worker_boxes(weights: Path, jpegs: list[bytes], batch: int) -> list[list[Box]]:
    """The boxes the worker's path (``workers.detect.detect``, batches of ``batch``) finds in each of ``jpegs``
    at the evaluation threshold."""
    from workers.detect import detect

    return [
        [_box(b) for b in f["boxes"]] for c in _batches(jpegs, batch) for f in detect(str(weights), EVAL_CONFIDENCE, c)
    ]


def evaluate(
    weights: Path,
    dataset_dir: Path,
    batch: int = 8,
    timed_images: int = 96,
    threads: tuple[int, ...] = (1,),
    cores: tuple[int, ...] = (),
    rounds: int = 2,
    float_weights: Path | None = None,
) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)  # as the worker's ONNX Runtime
    dataset = split(dataset_dir)
    ultralytics = Detector(weights, EVAL_CONFIDENCE)
    jpegs = [p.read_bytes() for p in dataset.val]
    found = {
        "ultralytics_predict": [ultralytics.detect(j) for j in jpegs],
        "worker": _worker_boxes(weights, jpegs, batch),
    }
    if float_weights is not None:
        found["worker_float"] = _worker_boxes(float_weights, jpegs, batch)
    return {
        "val_images": len(dataset.val),
        "train_images": len(dataset.train),
        "machine": f"{os.cpu_count()} CPU cores (shared)",
        "worker_model": runnable_model(weights, IMAGE_SIZE_PX).name,
        "ultralytics_val": ultralytics_val(ultralytics, dataset_dir),
        "map": {side: mean_average_precision(dataset.val, boxes, ultralytics.names) for side, boxes in found.items()},
    } | timings(weights, jpegs[:timed_images], batch, threads, cores, rounds, float_weights)


def timings(
    weights: Path,
    jpegs: list[bytes],
    batch: int,
    threads: tuple[int, ...],
    cores: tuple[int, ...],
    rounds: int,
    float_weights: Path | None = None,
) -> dict[str, Any]:
    """``speed`` thread for thread on each of ``threads``, then ``cores`` on each of ``cores`` (the worker on
    ``float_weights`` too, when given)."""
    result: dict[str, Any] = {}
    if threads:
        result["speed"] = [speed(weights, jpegs, batch, n, rounds) for n in threads]
    if cores:
        result["cores"] = [cores_speed(weights, jpegs, n, rounds, float_weights) for n in cores]
    return result


def _float_copy(weights: Path, folder: Path) -> Path:
    """A copy of the checkpoint ``weights`` in ``folder``, with no INT8 model beside it: the worker runs its float
    export (the same cached file as the original's)."""
    copy = folder / weights.name
    shutil.copyfile(weights, copy)
    return copy


def main() -> None:
    os.environ.setdefault("YOLO_OFFLINE", "1")
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--weights", default=str(SHIPPED_WEIGHTS))
    parser.add_argument("--data", default=str(SHARED_DATASET))
    parser.add_argument("--batch", type=int, default=8, help="frames per worker batch")
    parser.add_argument("--timed", type=int, default=96, help="val images timed")
    parser.add_argument("--threads", type=int, nargs="+", help="threads of each side, timed in turn (default 1)")
    parser.add_argument("--cores", type=int, nargs="+", default=[], help="cores of each side, timed in turn")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rounds over the timed images")
    parser.add_argument("--float-too", action="store_true", help="the worker on its float model as well")
    parser.add_argument("--speed-only", action="store_true", help="time only (no mAP)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    threads = tuple(args.threads or ([] if args.cores else [1]))
    weights = Path(args.weights)
    with ultralytics_output_on_stderr(), tempfile.TemporaryDirectory(prefix="insitu-float-") as scratch:
        float_weights = _float_copy(weights, Path(scratch)) if args.float_too else None
        if args.speed_only:
            jpegs = [p.read_bytes() for p in split(Path(args.data)).val[: args.timed]]
            result = timings(weights, jpegs, args.batch, threads, tuple(args.cores), args.rounds, float_weights)
        else:
            result = evaluate(
                weights, Path(args.data), args.batch, args.timed, threads, tuple(args.cores), args.rounds, float_weights
            )
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
