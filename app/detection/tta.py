"""Test-time augmentation: large doors and windows boxed again on the mirrored and the shrunk frame, averaged.

A trained model's box of a large item is off by a few per cent of its size, and the same way on every frame of
a goal's window, so stabilising over frames does not average it out. On duplex's 1.4 m doors and 4.8 m windows
the installation model's boxes were up to 80 px off an edge of the 1280 px frame, 10 cm of localisation
error, and such items are too large for a second look on a crop (``app.detection.roi``). The model's error
differs on the mirrored frame (one edge's lands on the other) and on the frame shrunk inside a grey canvas (the
item at another scale, as Ultralytics' ``augment=True`` shrinks it), so the confidence-weighted mean of a box
and its twins on those frames (same class, IoU at least ``SAME_OBJECT_IOU``) cancels much of it. Ultralytics'
own augmented inference keeps the most confident of such boxes (NMS), which keeps the error; here the twins are
averaged, as weighted box fusion does. Only ``FUSED_CLASSES`` are fused (a switch's box is the ROI model's), and
a box without twins stays as it is.

Plain NumPy and OpenCV, for any detector with ``detect_batch``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from app.detection.detector import Box
from app.detection.roi import SAME_OBJECT_IOU, BatchDetect
from app.inspection.stabilise import iou_matrix

FUSED_CLASSES = ("door", "window")
SHRINK = 0.8  # the shrunk frame's scale (Ultralytics' augmented inference uses 0.83 and 0.67)
CANVAS_GREY = 114  # the letterbox's grey around the shrunk frame


@dataclass(frozen=True)
class Augmented:
    """A frame made from the original (mirrored and/or shrunk by ``scale`` into the original's canvas, centred)
    and the way back: :meth:`to_frame` maps a box found on it to the original's pixels."""

    image: np.ndarray
    mirror: bool
    scale: float
    offset: tuple[int, int]

    def to_frame(self, box_px: Sequence[float]) -> tuple[float, float, float, float]:
        """A box in this frame's pixels as a box in the original's."""
        u0, v0, u1, v1 = (float(c) for c in box_px)
        if self.mirror:
            width = self.image.shape[1]  # the canvas keeps the original's size
            u0, u1 = width - u1, width - u0
        (du, dv), s = self.offset, self.scale
        return ((u0 - du) / s, (v0 - dv) / s, (u1 - du) / s, (v1 - dv) / s)


def augmented(image: np.ndarray, mirror: bool, scale: float = 1.0) -> Augmented:
    """``image`` mirrored left to right and/or shrunk by ``scale`` onto a grey canvas of its own size."""
    height, width = image.shape[:2]
    offset = (0, 0)
    if scale != 1.0:
        small_w, small_h = round(width * scale), round(height * scale)
        offset = ((width - small_w) // 2, (height - small_h) // 2)
        canvas = np.full_like(image, CANVAS_GREY)
        small = cv2.resize(image, (small_w, small_h), interpolation=cv2.INTER_AREA)
        canvas[offset[1] : offset[1] + small_h, offset[0] : offset[0] + small_w] = small
        image = canvas
    if mirror:
        image = np.ascontiguousarray(image[:, ::-1])
    return Augmented(image, mirror, scale, offset)


def augmentations(image: np.ndarray) -> list[Augmented]:
    """The frame's three other views: mirrored, shrunk, shrunk and mirrored."""
    return [augmented(image, True), augmented(image, False, SHRINK), augmented(image, True, SHRINK)]


def fused_with_twins(
    boxes: Sequence[Box], others: Sequence[Sequence[Box]], classes: Sequence[str] = FUSED_CLASSES
) -> list[Box]:
    """``boxes`` with each one of ``classes`` averaged with its twin in each of ``others`` (each another
    view's boxes in the same pixels: the one of its class overlapping most, at IoU ``SAME_OBJECT_IOU`` or
    more), weighted by confidence; a box keeps its confidence. Other classes, and boxes without twins, stay."""
    fused = []
    for box in boxes:
        corners, weights = [box.box_px], [box.confidence]
        for view in others if box.class_name in classes else ():
            same = [b for b in view if b.class_name == box.class_name]
            if not same:
                continue
            ious = iou_matrix([box.box_px], [b.box_px for b in same])[0]
            if ious.max() >= SAME_OBJECT_IOU:
                twin = same[int(np.argmax(ious))]
                corners.append(twin.box_px)
                weights.append(twin.confidence)
        if len(corners) == 1:
            fused.append(box)
            continue
        mean = np.average(corners, axis=0, weights=weights)
        fused.append(Box(box.class_name, box.confidence, tuple(float(v) for v in mean)))  # type: ignore[arg-type]
    return fused


def own_and_fused(detect_batch: BatchDetect, image: np.ndarray) -> tuple[list[Box], list[Box]]:
    """The frame's own boxes (one pass, as plain YOLO finds them) and the same with its doors and windows fused
    with their twins on :func:`augmentations` of it, from one batch of four frames."""
    views = augmentations(image)
    own, *on_views = detect_batch([image, *(v.image for v in views)])
    others = [
        [Box(b.class_name, b.confidence, view.to_frame(b.box_px)) for b in boxes]
        for view, boxes in zip(views, on_views, strict=True)
    ]
    return own, fused_with_twins(own, others)
