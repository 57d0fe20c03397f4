"""Workers' personal protective equipment: per person, helmet and vest present or missing, and where they stand.

The paper (V-B.4): "From the bounding box centers of the different PPE and their relative positions with
the person's bounding box center, the conclusion is drawn if a worker is wearing full PPE." The shipped
detector (``app.detection``) finds heads (``helmet``, ``no_helmet``) and upper bodies (``wear``: a vest,
``no_wear``), not persons: :func:`workers_ppe` makes one worker of a body and the head whose centre lies over
the body's width and whose bottom is near the body's top (within half the head's height; each used once,
nearest first), the worker's box their union. A head with no body is a worker whose vest is unknown
(``None``), a body with no head one whose helmet is unknown. :func:`locate_worker` places a worker in the
building by eqs. 6-7 at the range the lidar gives along its bearing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from app.detection.detector import Box
from app.inspection.localise import localise
from app.vision.camera import Camera

HEAD_CLASSES = {"helmet": True, "no_helmet": False}
BODY_CLASSES = {"wear": True, "no_wear": False}


@dataclass(frozen=True)
class WorkerPpe:
    """One worker: the union of their head and body boxes (pixels), whether a helmet and a vest were seen
    (None: that part of them was not detected), the lower confidence of the two, and the position of the
    box's centre (building frame, metres) once located."""

    box_px: tuple[float, float, float, float]
    helmet: bool | None
    vest: bool | None
    confidence: float
    position_building_m: tuple[float, float, float] | None = None

    @property
    def fully_equipped(self) -> bool:
        return self.helmet is True and self.vest is True


def _pairing_cost(head: Box, body: Box) -> float | None:
    """How far the head's bottom centre sits from the body's top centre (pixels), or None when the head is
    not on that body: its centre outside the body's width, or its bottom more than half its height above
    the body's top or below the body's middle."""
    hx1, hy1, hx2, hy2 = head.box_px
    bx1, by1, bx2, by2 = body.box_px
    u = (hx1 + hx2) / 2.0
    if not bx1 <= u <= bx2 or not by1 - 0.5 * (hy2 - hy1) <= hy2 <= (by1 + by2) / 2.0:
        return None
    return abs(u - (bx1 + bx2) / 2.0) + abs(hy2 - by1)


def workers_ppe(boxes: Sequence[Box]) -> list[WorkerPpe]:
    """The workers in one frame's (or one window's stable) PPE boxes, left to right; other classes are ignored."""
    heads = [b for b in boxes if b.class_name in HEAD_CLASSES]
    bodies = [b for b in boxes if b.class_name in BODY_CLASSES]
    pairs = sorted(
        (cost, i, j)
        for i, head in enumerate(heads)
        for j, body in enumerate(bodies)
        if (cost := _pairing_cost(head, body)) is not None
    )
    used_heads: set[int] = set()
    used_bodies: set[int] = set()
    workers = []
    for _, i, j in pairs:
        if i in used_heads or j in used_bodies:
            continue
        used_heads.add(i)
        used_bodies.add(j)
        head, body = heads[i], bodies[j]
        corners = np.array([head.box_px, body.box_px])
        union = (*corners[:, :2].min(axis=0), *corners[:, 2:].max(axis=0))
        confidence = min(head.confidence, body.confidence)
        workers.append(
            WorkerPpe(
                tuple(float(v) for v in union),
                HEAD_CLASSES[head.class_name],
                BODY_CLASSES[body.class_name],
                confidence,
            )
        )
    workers += [
        WorkerPpe(tuple(h.box_px), HEAD_CLASSES[h.class_name], None, h.confidence)
        for i, h in enumerate(heads)
        if i not in used_heads
    ]
    workers += [
        WorkerPpe(tuple(b.box_px), None, BODY_CLASSES[b.class_name], b.confidence)
        for j, b in enumerate(bodies)
        if j not in used_bodies
    ]
    return sorted(workers, key=lambda w: w.box_px[0])


def locate_worker(worker: WorkerPpe, depth_m: float, camera: Camera, T_building_camera: np.ndarray) -> WorkerPpe:
    """``worker`` with the position of its box's centre at ``depth_m`` along the camera's axis (eqs. 6-7)."""
    located = localise("person", worker.confidence, worker.box_px, depth_m, camera, T_building_camera)
    return replace(worker, position_building_m=tuple(float(v) for v in located.centre_building_m))
