"""Oriented boxes: the separating-axis test and box frames, vectorised over many box pairs.

A box is its centre (metres), its rotation ``R`` (columns: the box's own axes in the common frame) and its
half extents along those axes (metres). Functions take arrays of N boxes (``(N, 3)``, ``(N, 3, 3)``,
``(N, 3)``) and answer per pair, so one call checks every candidate pair of a wall at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Cross-product axes shorter than this come from (nearly) parallel edges and separate nothing new.
_PARALLEL_EPS = 1e-9


@dataclass(frozen=True)
class OrientedBoxes:
    """N oriented boxes: ``centres_m`` (N, 3), ``R`` (N, 3, 3), ``half_extents_m`` (N, 3)."""

    centres_m: np.ndarray
    R: np.ndarray
    half_extents_m: np.ndarray

    def __len__(self) -> int:
        return len(self.centres_m)

    def take(self, index: np.ndarray) -> OrientedBoxes:
        """The boxes at ``index`` (any integer index array), in that order."""
        return OrientedBoxes(self.centres_m[index], self.R[index], self.half_extents_m[index])


def overlap_depth_m(a: OrientedBoxes, b: OrientedBoxes) -> np.ndarray:
    """Per pair (a[i], b[i]): the smallest overlap along the 15 separating axes, in metres.

    Positive means the boxes interpenetrate by at least that much along every axis (a collision);
    zero means touching faces; negative means a separating axis exists (the gap along it).
    """
    A, B = a.R, b.R
    d = b.centres_m - a.centres_m
    axes = [A[:, :, k] for k in range(3)] + [B[:, :, k] for k in range(3)]
    axes += [np.cross(A[:, :, i], B[:, :, j]) for i in range(3) for j in range(3)]
    L = np.stack(axes, axis=1)  # (N, 15, 3)
    norm = np.linalg.norm(L, axis=2)
    usable = norm > _PARALLEL_EPS
    L = L / np.where(usable, norm, 1.0)[:, :, None]
    r_a = np.einsum("nak,nk->na", np.abs(np.einsum("nai,nik->nak", L, A)), a.half_extents_m)
    r_b = np.einsum("nak,nk->na", np.abs(np.einsum("nai,nik->nak", L, B)), b.half_extents_m)
    gap = np.abs(np.einsum("nai,ni->na", L, d))
    overlap = np.where(usable, r_a + r_b - gap, np.inf)
    return overlap.min(axis=1)


def to_box_frame(points_m: np.ndarray, boxes: OrientedBoxes) -> np.ndarray:
    """Points (N, 3) expressed in the frame of box i (origin at its centre), per pair."""
    return np.einsum("nji,nj->ni", boxes.R, points_m - boxes.centres_m)
