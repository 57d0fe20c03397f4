"""Regions of interest: a second, closer look of the detector where the BIM says each component is.

From a goal point's usual distance a switch or an outlet is 10 to 40 px tall in a 640 x 480 frame, 6 to 26 px
once the model shrinks the frame to its 416 px input: the installation model does not find them (AP50 0). The
BIM says where each one should be, so the frame is cropped around its expected box, a square ``context``
times the box's larger side, and the crop is resized to the ROI model's input: the item then spans about a
quarter of it. A model trained on such crops (``sim.roi_data``) looks there; its boxes are mapped back to the
frame and replace the frame's own boxes of its classes in that region. Doors and windows are looked at again by
the frame's own model, on a tighter crop at its own input size.

Plain geometry and NumPy/OpenCV, shared by the training crops and the mission's detection, so both crop alike.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from app.detection.detector import Box
from app.inspection.stabilise import iou_matrix

CONTEXT = 4.0
"""A region's side over its item's expected box's larger side for the ROI model (trained on 2.5 to 6): the item
and some wall around it."""
LEAST_CONTEXT = 2.5
"""The least context the ROI model was trained on (``sim.roi_data.CONTEXT``): an item larger than the frame's
shorter side over this is not looked at again (its square cut to the frame would cut the item)."""
FRAME_MODEL_CONTEXT = 1.5
"""The same for the frame's own model looking again at a door or window: it then fills two thirds of the
model's input, as from a goal right before it (at 2.5, duplex's upper casements were still missed)."""
MIN_SIDE_PX = 32.0
"""The least side of a region in the frame's pixels (an item a few pixels tall still gets some context)."""
SAME_OBJECT_IOU = 0.5  # two regions' boxes of one class overlapping this much are one object
EDGE_SHARE = 0.01  # a box within this share of a region's side from its edge is cut by it


@dataclass(frozen=True)
class Region:
    """A square of the frame, top-left ``(u0, v0)`` and ``side`` in its pixels (integers: a crop of pixels)."""

    u0: int
    v0: int
    side: int

    def holds(self, box_px: Sequence[float]) -> bool:
        """Whether ``box_px`` (the frame's pixels) lies inside the region, clear of its edges by ``EDGE_SHARE``
        of its side: a box the crop's edge cuts is of something the crop shows only in part."""
        margin = EDGE_SHARE * self.side
        low_u, low_v = self.u0 + margin, self.v0 + margin
        high_u, high_v = self.u0 + self.side - margin, self.v0 + self.side - margin
        u0, v0, u1, v1 = box_px
        return u0 >= low_u and v0 >= low_v and u1 <= high_u and v1 <= high_v

    def crop(self, image: np.ndarray, size_px: int) -> np.ndarray:
        """The region of ``image`` resized to ``size_px`` square (what the ROI model sees)."""
        part = image[self.v0 : self.v0 + self.side, self.u0 : self.u0 + self.side]
        return cv2.resize(part, (size_px, size_px), interpolation=cv2.INTER_LINEAR)

    def to_frame(self, box_px: Sequence[float], size_px: int) -> tuple[float, float, float, float]:
        """A box in the crop's ``size_px`` pixels as a box in the frame's."""
        scale = self.side / size_px
        u0, v0, u1, v1 = (float(c) * scale for c in box_px)
        return (u0 + self.u0, v0 + self.v0, u1 + self.u0, v1 + self.v0)

    def to_crop(self, box_px: Sequence[float], size_px: int) -> tuple[float, float, float, float]:
        """A box in the frame's pixels as a box in the crop's ``size_px`` pixels (not clipped)."""
        scale = size_px / self.side
        u0, v0, u1, v1 = box_px
        return ((u0 - self.u0) * scale, (v0 - self.v0) * scale, (u1 - self.u0) * scale, (v1 - self.v0) * scale)


def region_around(
    box_px: Sequence[float],
    width: int,
    height: int,
    context: float = CONTEXT,
    centre_shift: tuple[float, float] = (0.0, 0.0),
) -> Region:
    """The region of a ``width`` x ``height`` frame around the expected box ``box_px`` (``u0, v0, u1, v1``):
    ``context`` times its larger side (at least ``MIN_SIDE_PX``, at most the frame's shorter side), centred on
    it (moved by ``centre_shift`` times the side: the training crops' stand-in for a believed pose's error),
    shifted inside the frame."""
    u0, v0, u1, v1 = (float(c) for c in box_px)
    side = round(min(max(context * max(u1 - u0, v1 - v0), MIN_SIDE_PX), width, height))
    cu, cv = (u0 + u1) / 2 + centre_shift[0] * side, (v0 + v1) / 2 + centre_shift[1] * side
    left = round(float(np.clip(cu - side / 2, 0, width - side)))
    top = round(float(np.clip(cv - side / 2, 0, height - side)))
    return Region(left, top, side)


def fitting_context(box_px: Sequence[float], width: int, height: int, context: float, least: float) -> float | None:
    """``context``, or less down to ``least`` where the square would not fit a ``width`` x ``height`` frame
    whole around ``box_px``; None where not even ``least`` fits."""
    side = max(box_px[2] - box_px[0], box_px[3] - box_px[1], 1e-9)
    fitting = min(context, min(width, height) / side)
    return fitting if fitting >= least else None


BatchDetect = Callable[[list[np.ndarray]], list[list[Box]]]
"""Crops -> each one's boxes, most confident first: a detector's ``detect_batch``."""


@dataclass(frozen=True)
class Look:
    """What a model found looking at ``region`` for ``classes``: its boxes of those, in the frame's pixels."""

    region: Region
    classes: tuple[str, ...]
    boxes: list[Box]


def look_in_regions(
    detect_batch: BatchDetect, image: np.ndarray, regions: Sequence[Region], size_px: int, classes: Sequence[str]
) -> list[Look]:
    """``detect_batch`` on each region's crop of ``image`` at ``size_px``, its boxes of ``classes`` that the crop
    shows whole (:meth:`Region.holds`: a neighbour the crop cuts is the frame's to box) mapped back."""
    if not regions:
        return []
    found = detect_batch([r.crop(image, size_px) for r in regions])
    wanted = tuple(classes)
    looks = []
    for r, boxes in zip(regions, found, strict=True):
        mapped = [Box(b.class_name, b.confidence, r.to_frame(b.box_px, size_px)) for b in boxes]
        looks.append(Look(r, wanted, [b for b in mapped if b.class_name in wanted and r.holds(b.box_px)]))
    return looks


def merged_with_looks(frame_boxes: Sequence[Box], looks: Sequence[Look]) -> list[Box]:
    """The frame's boxes with the regions' looks in: a frame box of a class a look was for, wholly in that look's
    region, gives way to the look's boxes (a larger object the region cuts keeps the frame's box); boxes of one
    class from overlapping regions that overlap by ``SAME_OBJECT_IOU`` are one object, the most confident kept."""

    def looked_at(b: Box) -> bool:
        return any(b.class_name in look.classes and look.region.holds(b.box_px) for look in looks)

    kept = [b for b in frame_boxes if not looked_at(b)]
    looked: list[Box] = []
    for box in sorted((b for look in looks for b in look.boxes), key=lambda b: -b.confidence):
        same = [o.box_px for o in looked if o.class_name == box.class_name]
        if not same or iou_matrix([box.box_px], same).max() < SAME_OBJECT_IOU:
            looked.append(box)
    return kept + looked


class LookingDetector(Protocol):
    """What a second look needs of a detector (``Detector``, ``OnnxDetector``): its classes, input and batches."""

    names: dict[int, str]
    image_size_px: int

    def detect_batch(self, frames: Sequence[np.ndarray]) -> list[list[Box]]: ...


def look_again(
    image: np.ndarray,
    frame_boxes: Sequence[Box],
    expected: Sequence[tuple[str, Sequence[float]]],
    frame_model: LookingDetector,
    roi_model: LookingDetector,
) -> list[Box]:
    """The frame's boxes (``frame_boxes``, from ``frame_model`` on ``image``) after the second look at each
    ``expected`` item (its kind and box, ``image``'s pixels): the ROI model's classes on a square ``CONTEXT``
    times the item (down to ``LEAST_CONTEXT`` where the frame is too small), the frame model's other classes
    on one ``FRAME_MODEL_CONTEXT`` times it, an item whose square cannot fit the frame whole left to the frame's
    look (:func:`merged_with_looks`)."""
    height, width = image.shape[:2]
    roi_classes = tuple(roi_model.names[i] for i in sorted(roi_model.names))
    frame_classes = tuple(c for c in frame_model.names.values() if c not in roi_classes)
    looks: list[Look] = []
    for model, classes, context, least in (
        (roi_model, roi_classes, CONTEXT, LEAST_CONTEXT),
        (frame_model, frame_classes, FRAME_MODEL_CONTEXT, FRAME_MODEL_CONTEXT),
    ):
        regions = []
        for box in (box for kind, box in expected if kind in classes):
            fitting = fitting_context(box, width, height, context, least)
            if fitting is not None:
                regions.append(region_around(box, width, height, fitting))
        looks += look_in_regions(model.detect_batch, image, regions, model.image_size_px, classes)
    return merged_with_looks(frame_boxes, looks)
