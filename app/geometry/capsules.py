"""Capsules (a segment swept by a sphere) against oriented boxes, for arm-versus-wall collision checks.

A capsule is ``(p0_m, p1_m, radius_m)``. Its clearance to a box is the distance from its segment to the box
minus the radius: negative when they interpenetrate. The distance from a point moving along a segment to a
convex box is a convex function of the segment parameter, so a golden-section search on it finds the exact
minimum; it runs on all capsule-box pairs at once.
"""

from __future__ import annotations

import numpy as np

from app.geometry.obb import OrientedBoxes, to_box_frame

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0
_ITERATIONS = 36  # shrinks the bracket on the segment parameter to 0.618**36, about 3e-8


def point_box_distance_m(points_m: np.ndarray, boxes: OrientedBoxes) -> np.ndarray:
    """Per pair: distance from point i to box i, metres (0 inside)."""
    local = to_box_frame(points_m, boxes)
    outside = np.maximum(np.abs(local) - boxes.half_extents_m, 0.0)
    return np.linalg.norm(outside, axis=1)


def segment_box_distance_m(p0_m: np.ndarray, p1_m: np.ndarray, boxes: OrientedBoxes) -> np.ndarray:
    """Per pair: the shortest distance from segment i (``p0_m[i]`` to ``p1_m[i]``) to box i, metres."""
    p0 = np.asarray(p0_m, dtype=float)
    direction = np.asarray(p1_m, dtype=float) - p0

    def distance(t: np.ndarray) -> np.ndarray:
        return point_box_distance_m(p0 + t[:, None] * direction, boxes)

    lo = np.zeros(len(p0))
    hi = np.ones(len(p0))
    x1 = hi - _GOLDEN * (hi - lo)
    x2 = lo + _GOLDEN * (hi - lo)
    f1, f2 = distance(x1), distance(x2)
    for _ in range(_ITERATIONS):
        left = f1 <= f2  # the minimum lies in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        x2_new = np.where(left, x1, lo + _GOLDEN * (hi - lo))
        x1_new = np.where(left, hi - _GOLDEN * (hi - lo), x2)
        f_new = distance(np.where(left, x1_new, x2_new))
        f1, f2 = np.where(left, f_new, f2), np.where(left, f1, f_new)
        x1, x2 = x1_new, x2_new
    ends = np.minimum(distance(np.zeros(len(p0))), distance(np.ones(len(p0))))
    return np.minimum(np.minimum(f1, f2), ends)


def segment_point_distance_m(p0_m: np.ndarray, p1_m: np.ndarray, points_m: np.ndarray) -> np.ndarray:
    """Per pair: the distance from point i to segment i, metres (exact)."""
    direction = p1_m - p0_m
    length2 = np.einsum("ni,ni->n", direction, direction)
    t = np.einsum("ni,ni->n", points_m - p0_m, direction) / np.where(length2 > 0, length2, 1.0)
    closest = p0_m + np.clip(t, 0.0, 1.0)[:, None] * direction
    return np.linalg.norm(points_m - closest, axis=1)


def capsule_box_clearance_m(
    p0_m: np.ndarray, p1_m: np.ndarray, radius_m: np.ndarray | float, boxes: OrientedBoxes
) -> np.ndarray:
    """Per pair: segment-to-box distance minus the capsule radius (negative: they interpenetrate).

    Pairs whose bounding spheres stay apart (segment to box centre farther than the radius plus the box's
    half diagonal) are answered with that lower bound, which is positive, without the search."""
    p0, p1 = np.asarray(p0_m, dtype=float), np.asarray(p1_m, dtype=float)
    radius = np.broadcast_to(np.asarray(radius_m, dtype=float), (len(p0),))
    bound = segment_point_distance_m(p0, p1, boxes.centres_m) - np.linalg.norm(boxes.half_extents_m, axis=1)
    clearance = bound - radius
    close = np.flatnonzero(clearance <= 0)
    if len(close):
        exact = segment_box_distance_m(p0[close], p1[close], boxes.take(close))
        clearance[close] = exact - radius[close]
    return clearance
