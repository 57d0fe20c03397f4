"""Benchmark: the paper's moving average + K-means stabilisation against a ByteTrack consensus.

Both methods see the same seeded sequences of a robot standing at a goal point: a few objects, still in the
image, as a detector reports them with realistic noise: box jitter (1 px plus 2 % of the box's size per
coordinate), dropouts (a box missing in 15 % of frames, some in runs of 2-4), false boxes appearing about
every third frame and lasting 1-3 frames, a confidence distribution (true boxes ~ Beta(8, 2), lower for
small objects; false ones ~ Beta(3, 4)). Each method runs over a sliding window of ``WINDOW`` frames, its
output at a frame being what it keeps of the window ending there. Measured against the truth:

- flicker: the share of frames a true object is missing from the output (no output box of its class at
  IoU 0.5);
- jitter: the RMS frame-to-frame movement of a kept object's box centre (px) (the truth does not move);
- false persistence: the mean and longest run of frames an output box matching no true object lasts, and
  false box-frames per 100 frames;
- also the detector's raw numbers, for scale.

    python -m bench.stabilisation [--sequences N] [--frames N]

Prints one JSON line per method.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass

import numpy as np

from app.detection.detector import Box
from app.inspection.stabilise import DetectedFrame, StabilisationMethod, iou_matrix, stabilise

WINDOW = 15
IMAGE_PX = (1280, 960)
CLASSES = ("door", "window", "switch", "outlet", "board")


@dataclass(frozen=True)
class GoalSequence:
    """One simulated goal point: the true boxes (still) and what the detector reported per frame."""

    truth: list[tuple[str, np.ndarray]]
    frames: list[DetectedFrame]


def _true_objects(rng: np.random.Generator) -> list[tuple[str, np.ndarray]]:
    objects: list[tuple[str, np.ndarray]] = []
    while len(objects) < rng.integers(2, 6):
        name = str(rng.choice(CLASSES))
        w, h = (rng.uniform(150, 400), rng.uniform(350, 800)) if name == "door" else rng.uniform(25, 250, 2)
        x, y = rng.uniform(0, IMAGE_PX[0] - w), rng.uniform(0, IMAGE_PX[1] - h)
        box = np.array([x, y, x + w, y + h])
        if all(iou_matrix(box, b)[0, 0] == 0 for _, b in objects):
            objects.append((name, box))
    return objects


def simulated_sequence(seed: int, frame_count: int = 120) -> GoalSequence:
    """A seeded goal-point sequence with the detector noise the module docstring describes."""
    rng = np.random.default_rng(seed)
    truth = _true_objects(rng)
    dropped = np.zeros((frame_count, len(truth)), bool)
    for j in range(len(truth)):
        dropped[:, j] = rng.random(frame_count) < 0.1
        for start in rng.integers(0, frame_count, 2):  # runs of 2-4 missing frames
            dropped[start : start + rng.integers(2, 5), j] = True
    false_boxes: list[tuple[int, int, str, np.ndarray, float]] = []  # first frame, length, class, box, conf
    for start in np.flatnonzero(rng.random(frame_count) < 0.3):
        w, h = rng.uniform(20, 200, 2)
        x, y = rng.uniform(0, IMAGE_PX[0] - w), rng.uniform(0, IMAGE_PX[1] - h)
        conf = float(rng.beta(3, 4))
        false_boxes.append(
            (int(start), int(rng.integers(1, 4)), str(rng.choice(CLASSES)), np.array([x, y, x + w, y + h]), conf)
        )
    frames = []
    for t in range(frame_count):
        boxes = []
        for j, (name, box) in enumerate(truth):
            if dropped[t, j]:
                continue
            size = np.tile(box[2:] - box[:2], 2)
            noisy = box + rng.normal(0.0, 1.0 + 0.02 * size)
            small = min(size[:2]) < 60
            conf = float(np.clip(rng.beta(8, 2) - (0.15 if small else 0.0), 0.05, 1.0))
            boxes.append(Box(name, conf, tuple(float(v) for v in noisy)))
        for start, length, name, box, conf in false_boxes:
            if start <= t < start + length:
                boxes.append(Box(name, conf, tuple(float(v) for v in box + rng.normal(0.0, 2.0, 4))))
        frames.append(DetectedFrame(t, boxes))
    return GoalSequence(truth, frames)


@dataclass
class Measures:
    """Flicker, jitter and false persistence of one method's output over one or more sequences."""

    missing: int = 0
    object_frames: int = 0
    jitter_sq: float = 0.0
    jitter_steps: int = 0
    false_runs: list[int] | None = None
    false_box_frames: int = 0
    frames: int = 0

    def summary(self) -> dict[str, float]:
        runs = self.false_runs or [0]
        return {
            "flicker": round(self.missing / max(self.object_frames, 1), 4),
            "jitter_px": round(float(np.sqrt(self.jitter_sq / max(self.jitter_steps, 1))), 3),
            "false_run_mean_frames": round(float(np.mean(runs)), 2) if self.false_runs else 0.0,
            "false_run_max_frames": int(max(runs)),
            "false_box_frames_per_100": round(100.0 * self.false_box_frames / max(self.frames, 1), 2),
        }


def measure(sequence: GoalSequence, outputs: list[list[tuple[str, np.ndarray]]], into: Measures) -> None:
    """Add one method's per-frame output (class, box) on ``sequence`` to ``into``."""
    into.false_runs = into.false_runs or []
    last_centre: dict[int, np.ndarray] = {}
    open_false: list[tuple[str, np.ndarray, int]] = []  # class, box, run length so far
    for boxes in outputs:
        into.frames += 1
        matched_out: set[int] = set()
        for j, (name, truth_box) in enumerate(sequence.truth):
            into.object_frames += 1
            candidates = [i for i, (n, _) in enumerate(boxes) if n == name and i not in matched_out]
            ious = iou_matrix(truth_box, np.array([boxes[i][1] for i in candidates]))[0] if candidates else []
            if not len(ious) or max(ious) < 0.5:
                into.missing += 1
                last_centre.pop(j, None)
                continue
            i = candidates[int(np.argmax(ious))]
            matched_out.add(i)
            centre = (boxes[i][1][:2] + boxes[i][1][2:]) / 2.0
            if j in last_centre:
                into.jitter_sq += float(np.sum((centre - last_centre[j]) ** 2))
                into.jitter_steps += 1
            last_centre[j] = centre
        false_now = [(boxes[i][0], boxes[i][1]) for i in range(len(boxes)) if i not in matched_out]
        into.false_box_frames += len(false_now)
        still: list[tuple[str, np.ndarray, int]] = []
        for name, box in false_now:
            previous = [k for k, (n, b, _) in enumerate(open_false) if n == name and iou_matrix(box, b)[0, 0] > 0.3]
            run = open_false.pop(previous[0])[2] + 1 if previous else 1
            still.append((name, box, run))
        into.false_runs += [run for _, _, run in open_false]  # runs that ended
        open_false = still
    into.false_runs += [run for _, _, run in open_false]


def sliding_output(sequence: GoalSequence, method: StabilisationMethod | None) -> list[list[tuple[str, np.ndarray]]]:
    """Per frame from the window's end on: what ``method`` keeps of the window ending there (None: the raw
    detector)."""
    out = []
    for end in range(WINDOW, len(sequence.frames) + 1):
        window = sequence.frames[end - WINDOW : end]
        if method is None:
            out.append([(b.class_name, np.asarray(b.box_px)) for b in window[-1].boxes])
        else:
            out.append([(b.class_name, np.asarray(b.box_px)) for b in stabilise(window, method=method)])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=8)
    parser.add_argument("--frames", type=int, default=100)
    args = parser.parse_args()
    sequences = [simulated_sequence(seed, args.frames) for seed in range(args.sequences)]
    for method in (None, "kmeans", "tracks"):
        measures = Measures()
        started = time.perf_counter()
        windows = 0
        for sequence in sequences:
            output = sliding_output(sequence, method)
            windows += len(output)
            measure(sequence, output, measures)
        elapsed_ms = (time.perf_counter() - started) * 1000.0 / windows
        line = {"method": method or "detector", **measures.summary(), "ms_per_window": round(elapsed_ms, 2)}
        print(json.dumps({**line, "sequences": len(sequences), "frames": args.frames, "window": WINDOW}))


if __name__ == "__main__":
    main()
