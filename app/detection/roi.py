"""Regions of interest: a second, closer look of the detector where the BIM says a small component is.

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


@dataclass(frozen=True)
class Region:
    """A square of the frame, top-left ``(u0, v0)`` and ``side`` in its pixels (integers: a crop of pixels)."""

    u0: int
    v0: int
    side: int

    def contains(self, u: float, v: float) -> bool:
        return self.u0 <= u < self.u0 + self.side and self.v0 <= v < self.v0 + self.side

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
    """``detect_batch`` on each region's crop of ``image`` at ``size_px``, its boxes of ``classes`` mapped back."""
    if not regions:
        return []
    found = detect_batch([r.crop(image, size_px) for r in regions])
    wanted = tuple(classes)
    return [
        Look(
            r,
            wanted,
            [Box(b.class_name, b.confidence, r.to_frame(b.box_px, size_px)) for b in boxes if b.class_name in wanted],
        )
        for r, boxes in zip(regions, found, strict=True)
    ]


def merged_with_looks(frame_boxes: Sequence[Box], looks: Sequence[Look]) -> list[Box]:
    """The frame's boxes with the regions' looks in: a frame box of a class a look was for, its centre in that
    look's region, gives way to the look's boxes; boxes of one class from overlapping regions that overlap by
    ``SAME_OBJECT_IOU`` are one object, the most confident kept."""

    def looked_at(b: Box) -> bool:
        u, v = (b.box_px[0] + b.box_px[2]) / 2, (b.box_px[1] + b.box_px[3]) / 2
        return any(b.class_name in look.classes and look.region.contains(u, v) for look in looks)

    kept = [b for b in frame_boxes if not looked_at(b)]
    looked: list[Box] = []
    for box in sorted((b for look in looks for b in look.boxes), key=lambda b: -b.confidence):
        same = [o.box_px for o in looked if o.class_name == box.class_name]
        if not same or iou_matrix([box.box_px], same).max() < SAME_OBJECT_IOU:
            looked.append(box)
    return kept + looked
