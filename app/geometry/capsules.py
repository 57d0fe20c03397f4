"""Capsules (a segment swept by a sphere) against oriented boxes, for arm-versus-wall collision checks.

A capsule is ``(p0_m, p1_m, radius_m)``. Its clearance to a box is the distance from its segment to the box
minus the radius: negative when they interpenetrate. The distance from a point moving along a segment to a
convex box is a convex function of the segment parameter, piecewise quadratic in it, so its exact minimum is
found in closed form; it runs on all capsule-box pairs at once.
"""

from __future__ import annotations

import numpy as np

from app.geometry.obb import OrientedBoxes, to_box_frame


def point_box_distance_m(points_m: np.ndarray, boxes: OrientedBoxes) -> np.ndarray:
    """Per pair: distance from point i to box i, metres (0 inside)."""
    local = to_box_frame(points_m, boxes)
    outside = np.maximum(np.abs(local) - boxes.half_extents_m, 0.0)
    return np.linalg.norm(outside, axis=1)


def segment_box_distance_m(p0_m: np.ndarray, p1_m: np.ndarray, boxes: OrientedBoxes) -> np.ndarray:
    """Per pair: the shortest distance from segment i (``p0_m[i]`` to ``p1_m[i]``) to box i, metres (exact).

    In the box's frame the point at parameter t is ``a + t d``, and its squared distance to the box is the sum
    over the axes of ``max(|a + t d| - h, 0)**2``: a quadratic in t between the parameters where a coordinate
    crosses a face's plane (``a + t d = +-h``). The least over those pieces of each piece's clipped vertex is
    the minimum."""
    p0 = np.asarray(p0_m, dtype=float)
    a = to_box_frame(p0, boxes)
    d = np.einsum("nji,nj->ni", boxes.R, np.asarray(p1_m, dtype=float) - p0)
    h = boxes.half_extents_m
    with np.errstate(divide="ignore", invalid="ignore"):
        crossings = np.concatenate(((h - a) / d, (-h - a) / d), axis=1)  # nan or +-inf along an axis d is 0 on
    knots = np.sort(np.clip(np.nan_to_num(crossings, nan=0.0), 0.0, 1.0), axis=1)
    ends = np.zeros((len(p0), 1)), np.ones((len(p0), 1))
    bounds = np.concatenate((ends[0], knots, ends[1]), axis=1)
    lo, hi = bounds[:, :-1, None], bounds[:, 1:, None]  # (N, 7, 1): the pieces
    a, d, h = a[:, None], d[:, None], h[:, None]
    q = a + (lo + hi) / 2 * d  # each piece's middle point: which coordinates lie outside, on which side
    outside = np.abs(q) > h
    slope = np.where(outside, d * d, 0.0).sum(axis=2, keepdims=True)
    pull = np.where(outside, d * (np.sign(q) * h - a), 0.0).sum(axis=2, keepdims=True)
    t = np.clip(np.divide(pull, slope, out=(lo + hi) / 2, where=slope > 0), lo, hi)
    gap = np.maximum(np.abs(a + t * d) - h, 0.0)
    return np.sqrt((gap * gap).sum(axis=2)).min(axis=1)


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
