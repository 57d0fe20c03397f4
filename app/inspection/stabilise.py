"""Stable boxes from a detector's frames at one goal point: the second paper's moving average and K-means.

The paper (IV-A): "the YOLOv3 detector suffers from high variance in bounding box predictions, false
detection, and misclassifications. Thus, the moving average is applied to avoid the coordinates of the
bounding boxes from changing dramatically with respect to time. On top of that, to ensure detection
consistency, detections across multiple frames are processed using a K-means clustering algorithm which
outputs only the detections that are consistent across multiple frames and removes sparsely occurring
false detections."

:func:`stabilise` does that over a window of frames (``method="kmeans"``): each box is linked to the box of
its class it overlaps most in the frame before, and replaced by the mean of its last ``smoothing_frames``
linked boxes (the moving average); the smoothed boxes of each class are clustered by K-means
(scikit-learn) on their centre and size, with K the least number of clusters, starting from the most boxes
of that class in any one frame, that leaves every box overlapping its cluster's mean box (IoU at least
``cluster_iou``); a cluster survives only when it holds boxes from at least ``min_support`` of the
window's frames. ``method="tracks"`` is the alternative the benchmark measures it against: a tracker-based
consensus, Ultralytics' ByteTrack run offline over the window, a track surviving on the same support.
``bench/stabilisation.py`` measures both on the same simulated sequences; ``bench/RESULTS.md`` says which
is the default and why.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Literal

import numpy as np
from sklearn.cluster import KMeans

from app.core.problems import InputError
from app.detection.detector import Box

StabilisationMethod = Literal["kmeans", "tracks"]
DEFAULT_METHOD: StabilisationMethod = "kmeans"
MIN_SUPPORT = 0.5  # a cluster must hold boxes from half the window's frames
SMOOTHING_FRAMES = 3  # the moving average's length
CLUSTER_IOU = 0.5  # every box of a cluster overlaps the cluster's mean box at least this much


@dataclass(frozen=True)
class DetectedFrame:
    """One frame's detections: the frame's sequence number on the robot's stream and its boxes."""

    frame_seq: int
    boxes: Sequence[Box]


@dataclass(frozen=True)
class StableBox:
    """A detection consistent across the window: its class, mean box ``(x1, y1, x2, y2)`` in pixels, mean
    confidence, ``support`` (the share of the window's frames it was seen in) and the frame it was seen
    best in (highest confidence)."""

    class_name: str
    box_px: tuple[float, float, float, float]
    confidence: float
    support: float
    frame_seq: int

    @property
    def centre_px(self) -> tuple[float, float]:
        x1, y1, x2, y2 = self.box_px
        return ((x1 + x2) / 2.0, (y1 + y2) / 2.0)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box of ``a`` (N x 4, x1 y1 x2 y2) with every box of ``b`` (M x 4)."""
    a, b = np.asarray(a, dtype=float).reshape(-1, 4), np.asarray(b, dtype=float).reshape(-1, 4)
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=2)
    area_a = np.prod(a[:, 2:] - a[:, :2], axis=1)
    area_b = np.prod(b[:, 2:] - b[:, :2], axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


@dataclass
class _Sample:
    """A box of the window after the moving average, with where it came from."""

    frame: int  # index in the window
    class_name: str
    box: np.ndarray  # smoothed x1 y1 x2 y2
    confidence: float
    frame_seq: int


def moving_average(frames: Sequence[DetectedFrame], smoothing_frames: int = SMOOTHING_FRAMES) -> list[_Sample]:
    """Every box of ``frames``, each replaced by the mean of its last ``smoothing_frames`` linked boxes: a box
    is linked to the box of its class in the frame before that it overlaps most (IoU over 0.3), one to one."""
    samples: list[_Sample] = []
    previous: list[tuple[str, np.ndarray, list[np.ndarray]]] = []  # class, raw box, history of raw boxes
    for index, frame in enumerate(frames):
        current: list[tuple[str, np.ndarray, list[np.ndarray]]] = []
        taken: set[int] = set()
        for box in frame.boxes:
            raw = np.asarray(box.box_px, dtype=float)
            history = [raw]
            candidates = [(j, p) for j, p in enumerate(previous) if p[0] == box.class_name and j not in taken]
            if candidates:
                ious = iou_matrix(raw, np.array([p[1] for _, p in candidates]))[0]
                best = int(np.argmax(ious))
                if ious[best] > 0.3:
                    taken.add(candidates[best][0])
                    history = (candidates[best][1][2] + [raw])[-smoothing_frames:]
            current.append((box.class_name, raw, history))
            samples.append(_Sample(index, box.class_name, np.mean(history, axis=0), box.confidence, frame.frame_seq))
        previous = current
    return samples


def _kmeans_clusters(samples: list[_Sample], cluster_iou: float) -> list[list[_Sample]]:
    """K-means on one class's boxes (centre and size): the least K, from the most boxes in one frame, that
    leaves every box overlapping its cluster's mean box at least ``cluster_iou``."""
    boxes = np.array([s.box for s in samples])
    features = np.column_stack(((boxes[:, :2] + boxes[:, 2:]) / 2.0, boxes[:, 2:] - boxes[:, :2]))
    per_frame = np.bincount([s.frame for s in samples])
    k = int(per_frame.max())
    while True:
        labels = (
            KMeans(n_clusters=k, n_init=1, random_state=0).fit_predict(features)
            if k > 1
            else np.zeros(len(samples), int)
        )
        means = np.array([boxes[labels == c].mean(axis=0) for c in range(k)])
        overlap = iou_matrix(boxes, means)[np.arange(len(samples)), labels]
        if k >= len(samples) or overlap.min() >= cluster_iou:
            return [[s for s, label in zip(samples, labels, strict=True) if label == c] for c in range(k)]
        k += 1


def _stable(cluster: list[_Sample], window: int, min_support: float) -> StableBox | None:
    """The cluster's mean box when it holds boxes from at least ``min_support`` of the window's frames."""
    support = len({s.frame for s in cluster}) / window
    if support < min_support:
        return None
    best = max(cluster, key=lambda s: s.confidence)
    box = np.mean([s.box for s in cluster], axis=0)
    confidence = float(np.mean([s.confidence for s in cluster]))
    return StableBox(best.class_name, tuple(float(v) for v in box), confidence, support, best.frame_seq)


def _track_clusters(frames: Sequence[DetectedFrame]) -> list[list[_Sample]]:
    """ByteTrack (Ultralytics' tracker, offline) over the window: each track's detections, as they came."""
    from ultralytics.trackers.byte_tracker import BYTETracker

    tracker = BYTETracker(
        SimpleNamespace(
            track_high_thresh=0.25,
            track_low_thresh=0.1,
            new_track_thresh=0.25,
            track_buffer=len(frames),
            match_thresh=0.8,
            fuse_score=True,
        )
    )
    classes = sorted({b.class_name for f in frames for b in f.boxes})
    tracks: dict[int, list[_Sample]] = {}
    for index, frame in enumerate(frames):
        boxes = frame.boxes
        xyxy = np.array([b.box_px for b in boxes], dtype=float).reshape(-1, 4)
        results = _TrackerInput(
            np.column_stack(((xyxy[:, :2] + xyxy[:, 2:]) / 2.0, xyxy[:, 2:] - xyxy[:, :2])),
            np.array([b.confidence for b in boxes], dtype=float),
            np.array([classes.index(b.class_name) for b in boxes], dtype=float),
        )
        for row in tracker.update(results):
            box = boxes[int(row[7])]
            sample = _Sample(index, box.class_name, np.asarray(box.box_px, float), box.confidence, frame.frame_seq)
            tracks.setdefault(int(row[4]), []).append(sample)
    return list(tracks.values())


@dataclass
class _TrackerInput:
    """Detections as Ultralytics' trackers read them: ``xywh`` (centre, size), ``conf``, ``cls``."""

    xywh: np.ndarray
    conf: np.ndarray
    cls: np.ndarray

    def __len__(self) -> int:
        return len(self.conf)

    def __getitem__(self, mask: np.ndarray) -> _TrackerInput:
        return _TrackerInput(self.xywh[mask], self.conf[mask], self.cls[mask])


def stabilise(
    frames: Sequence[DetectedFrame],
    *,
    method: StabilisationMethod = DEFAULT_METHOD,
    min_support: float = MIN_SUPPORT,
    smoothing_frames: int = SMOOTHING_FRAMES,
    cluster_iou: float = CLUSTER_IOU,
) -> list[StableBox]:
    """The detections consistent across ``frames`` (a window at one goal point), most supported first.

    ``method="kmeans"``: the paper's moving average over ``smoothing_frames`` and K-means over the window;
    ``method="tracks"``: ByteTrack's tracks. Either way a detection survives when seen in at least
    ``min_support`` of the frames."""
    if method not in ("kmeans", "tracks"):
        raise InputError.at("Invalid stabilisation", "must be 'kmeans' or 'tracks'", "method")
    if not 0.0 < min_support <= 1.0:
        raise InputError.at("Invalid stabilisation", "must be in (0, 1]", "min_support")
    if smoothing_frames < 1:
        raise InputError.at("Invalid stabilisation", "must be at least 1", "smoothing_frames")
    if not frames:
        return []
    if method == "tracks":
        clusters = _track_clusters(frames)
    else:
        samples = moving_average(frames, smoothing_frames)
        clusters = []
        for class_name in sorted({s.class_name for s in samples}):
            clusters += _kmeans_clusters([s for s in samples if s.class_name == class_name], cluster_iou)
    stable = [b for c in clusters if c and (b := _stable(c, len(frames), min_support)) is not None]
    return sorted(stable, key=lambda b: (-b.support, -b.confidence))
