"""Volumetric collisions and support of a laid-out wall, per block (the paper's colour coding).

Candidate pairs come from a k-d tree over block centres (SciPy ``cKDTree.query_pairs``): only blocks whose
bounding spheres meet, in the same course or adjacent courses, are tested, so a wall of N blocks costs
O(N), not O(N^2). Each candidate pair gets the oriented-box separating-axis test; a pair *collides* when
the boxes interpenetrate by more than ``tolerance_m`` along every axis (dry-stacked blocks touching face
to face do not collide).

A block above the bottom course is *supported* when (a) at least ``min_support_fraction`` of its bottom
face rests on blocks of the course below and (b) its centre lies within the extent of the resting part,
so it cannot tip over the edge it overhangs. Bottom-course blocks stand on the ground. Nothing is moved:
the designer resolves what is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from app.assembly.layout import Layout
from app.geometry.obb import overlap_depth_m

TOLERANCE_M = 1e-4
MIN_SUPPORT_FRACTION = 0.25
_SAMPLES_ALONG, _SAMPLES_ACROSS = 17, 3  # bottom-face sample grid for support


@dataclass(frozen=True)
class WallCheck:
    """``collisions``: (M, 2) block index pairs (i < j) with ``depths_m`` (M,) of interpenetration;
    ``support_fraction`` (N,) of each block's bottom face resting on the course below (1 for the bottom
    course); ``unsupported``: indices of blocks that fail the support rule."""

    collisions: np.ndarray
    depths_m: np.ndarray
    support_fraction: np.ndarray
    unsupported: np.ndarray


def neighbour_pairs(layout: Layout) -> np.ndarray:
    """(M, 2) index pairs of blocks in the same or adjacent courses whose bounding spheres meet."""
    radius = float(np.linalg.norm(layout.half_extents_m))
    pairs = cKDTree(layout.centres_m).query_pairs(2 * radius, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), dtype=int)
    near = pairs[np.abs(layout.course[pairs[:, 0]] - layout.course[pairs[:, 1]]) <= 1]
    return near[np.lexsort((near[:, 1], near[:, 0]))]


def _footprint_samples(layout: Layout) -> np.ndarray:
    """(S, 3) sample points on a block's bottom face, in the block's frame (cell centres of a grid)."""
    hx, hy, hz = layout.half_extents_m
    xs = -hx + (np.arange(_SAMPLES_ALONG) + 0.5) * (2 * hx / _SAMPLES_ALONG)
    ys = -hy + (np.arange(_SAMPLES_ACROSS) + 0.5) * (2 * hy / _SAMPLES_ACROSS)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, -hz)], axis=1)


def _support(
    layout: Layout, pairs: np.ndarray, tolerance_m: float, min_fraction: float
) -> tuple[np.ndarray, np.ndarray]:
    """Support fraction (N,) and the indices of unsupported blocks."""
    n = len(layout)
    local = _footprint_samples(layout)
    rested = np.zeros((n, len(local)), dtype=bool)
    # Orient every candidate pair as (upper, lower) and keep those one course apart.
    upper = np.where(layout.course[pairs[:, 0]] > layout.course[pairs[:, 1]], pairs[:, 0], pairs[:, 1])
    lower = np.where(upper == pairs[:, 0], pairs[:, 1], pairs[:, 0])
    stacked = layout.course[upper] == layout.course[lower] + 1
    upper, lower = upper[stacked], lower[stacked]
    if len(upper):
        R = layout.rotations()
        # Each pair's sample points in the lower block's frame: R_l^T (c_u + R_u p - c_l).
        R_rel = np.einsum("nji,njk->nik", R[lower], R[upper])
        t_rel = np.einsum("nji,nj->ni", R[lower], layout.centres_m[upper] - layout.centres_m[lower])
        in_lower = np.einsum("nij,sj->nsi", R_rel, local) + t_rel[:, None, :]
        inside = np.all(np.abs(in_lower) <= layout.half_extents_m + tolerance_m, axis=2)
        np.logical_or.at(rested, upper, inside)
    fraction = rested.mean(axis=1)
    fraction[layout.course == 0] = 1.0
    # The centre must lie within the extent of the resting samples, along and across the block.
    x, y = local[:, 0], local[:, 1]
    big = np.inf
    x_min = np.where(rested, x, big).min(axis=1)
    x_max = np.where(rested, x, -big).max(axis=1)
    y_min = np.where(rested, y, big).min(axis=1)
    y_max = np.where(rested, y, -big).max(axis=1)
    over_support = (x_min <= 0) & (x_max >= 0) & (y_min <= 0) & (y_max >= 0)
    ok = (layout.course == 0) | ((fraction >= min_fraction) & over_support)
    return fraction, np.flatnonzero(~ok)


def check_layout(
    layout: Layout, tolerance_m: float = TOLERANCE_M, min_support_fraction: float = MIN_SUPPORT_FRACTION
) -> WallCheck:
    """Collisions between neighbouring blocks and the support of every block (see the module doc)."""
    pairs = neighbour_pairs(layout)
    boxes = layout.boxes()
    depth = overlap_depth_m(boxes.take(pairs[:, 0]), boxes.take(pairs[:, 1])) if len(pairs) else np.zeros(0)
    colliding = depth > tolerance_m
    fraction, unsupported = _support(layout, pairs, tolerance_m, min_support_fraction)
    return WallCheck(
        collisions=pairs[colliding],
        depths_m=depth[colliding],
        support_fraction=fraction,
        unsupported=unsupported,
    )
