"""Oriented-box separating-axis test and capsule clearances against independent truths."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from app.geometry.capsules import (
    capsule_box_clearance_m,
    point_box_distance_m,
    segment_box_distance_m,
    segment_point_distance_m,
)
from app.geometry.obb import OrientedBoxes, overlap_depth_m


def boxes(centres, rotations, halves) -> OrientedBoxes:
    return OrientedBoxes(np.asarray(centres, float), np.asarray(rotations, float), np.asarray(halves, float))


def one(centre, R=None, half=(0.5, 0.5, 0.5)) -> OrientedBoxes:
    return boxes([centre], [np.eye(3) if R is None else R], [half])


def test_axis_aligned_overlap_and_gap_are_exact():
    a = one([0, 0, 0])
    np.testing.assert_allclose(overlap_depth_m(a, one([0.9, 0, 0]))[0], 0.1, atol=1e-15)
    np.testing.assert_allclose(overlap_depth_m(a, one([1.25, 0.2, 0]))[0], -0.25)
    np.testing.assert_allclose(overlap_depth_m(a, one([1.0, 0, 0]))[0], 0.0, atol=1e-15)  # touching faces


def test_rotated_box_corner_into_a_face():
    R = Rotation.from_euler("z", 45, degrees=True).as_matrix()
    reach = 0.5 * np.sqrt(2)  # the rotated box's corner reaches this far along x
    depth = overlap_depth_m(one([0, 0, 0]), one([0.5 + reach - 0.01, 0, 0], R))
    np.testing.assert_allclose(depth, 0.01, atol=1e-12)


def test_edge_edge_separation_is_found_by_a_cross_axis():
    # Two long thin bars crossing at right angles, one above the other: only an edge-cross axis separates.
    Rz = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    a = one([0, 0, 0], np.eye(3), (1.0, 0.05, 0.05))
    b = one([0, 0, 0.11], Rz, (1.0, 0.05, 0.05))
    np.testing.assert_allclose(overlap_depth_m(a, b)[0], -0.01, atol=1e-12)


def _intersect_by_lp(c1, R1, h1, c2, R2, h2) -> bool:
    """Truth: is there a point inside both boxes (shrunk slightly)? A feasibility linear programme."""
    rows, rhs = [], []
    for c, R, h in ((c1, R1, h1), (c2, R2, h2)):
        for k in range(3):
            axis = R[:, k]
            rows += [axis, -axis]
            rhs += [axis @ c + h[k] * 0.999, -(axis @ c) + h[k] * 0.999]
    res = linprog(np.zeros(3), A_ub=np.array(rows), b_ub=np.array(rhs), bounds=[(None, None)] * 3)
    return res.status == 0


def test_random_pairs_agree_with_linear_programming_truth():
    rng = np.random.default_rng(11)
    n = 300
    c1 = rng.uniform(-0.2, 0.2, (n, 3))
    c2 = rng.uniform(-1.0, 1.0, (n, 3))
    R1 = Rotation.random(n, random_state=1).as_matrix()
    R2 = Rotation.random(n, random_state=2).as_matrix()
    h1 = rng.uniform(0.1, 0.5, (n, 3))
    h2 = rng.uniform(0.1, 0.5, (n, 3))
    depth = overlap_depth_m(boxes(c1, R1, h1), boxes(c2, R2, h2))
    decided = np.abs(depth) > 0.01  # the LP shrinks boxes by 0.1 %; skip the near-touching few
    truth = np.array([_intersect_by_lp(c1[i], R1[i], h1[i], c2[i], R2[i], h2[i]) for i in range(n)])
    assert decided.sum() > 250
    np.testing.assert_array_equal((depth > 0)[decided], truth[decided])
    assert truth.sum() > 30 and (~truth).sum() > 30  # both outcomes are exercised


def test_point_box_distance_inside_beside_a_face_and_off_a_corner():
    R = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    b = boxes([[1, 1, 0]] * 3, [R] * 3, [[0.2, 0.1, 0.05]] * 3)
    inside = np.array([1, 1, 0]) + R @ np.array([0.19, -0.09, 0.04])
    outside = np.array([1, 1, 0]) + R @ np.array([0.2, 0.0, 0.05 + 0.3])
    corner = np.array([1, 1, 0]) + R @ np.array([0.2 + 0.03, 0.1 + 0.04, 0.0])
    pts = np.array([inside, outside, corner])
    np.testing.assert_allclose(point_box_distance_m(pts, b), [0.0, 0.3, 0.05], atol=1e-12)


def test_segment_box_distance_matches_dense_sampling():
    rng = np.random.default_rng(5)
    n = 200
    b = boxes(
        rng.uniform(-0.3, 0.3, (n, 3)), Rotation.random(n, random_state=3).as_matrix(), rng.uniform(0.05, 0.3, (n, 3))
    )
    p0 = rng.uniform(-1, 1, (n, 3))
    p1 = rng.uniform(-1, 1, (n, 3))
    got = segment_box_distance_m(p0, p1, b)
    t = np.linspace(0, 1, 4001)
    brute = np.array(
        [point_box_distance_m(p0[i] + t[:, None] * (p1[i] - p0[i]), b.take(np.full(len(t), i))).min() for i in range(n)]
    )
    assert np.all(got <= brute + 1e-12)  # never worse than any sample
    np.testing.assert_allclose(got, brute, atol=2e-4)  # and as good as the densest sampling
    assert (got == 0).sum() > 10 and (got > 0.1).sum() > 10


def test_capsule_above_a_block_has_the_expected_clearance():
    block = one([0, 0, 0], np.eye(3), (0.085, 0.035, 0.01))
    # A horizontal capsule 5 cm above the top face, radius 1 cm: clearance 4 cm.
    clearance = capsule_box_clearance_m(np.array([[-1, 0, 0.06]]), np.array([[1, 0, 0.06]]), 0.01, block)
    np.testing.assert_allclose(clearance, [0.04], atol=1e-9)


def test_far_capsules_get_a_positive_lower_bound_and_touching_ones_the_exact_clearance():
    rng = np.random.default_rng(9)
    n = 400
    centres = rng.uniform(-1, 1, (n, 3))
    b = boxes(centres, Rotation.random(n, random_state=4).as_matrix(), rng.uniform(0.05, 0.2, (n, 3)))
    p0 = centres + rng.uniform(-0.5, 0.5, (n, 3))
    p1 = p0 + rng.uniform(-0.3, 0.3, (n, 3))
    radius = rng.uniform(0.01, 0.1, n)
    got = capsule_box_clearance_m(p0, p1, radius, b)
    exact = segment_box_distance_m(p0, p1, b) - radius
    touching = exact <= 0
    np.testing.assert_allclose(got[touching], exact[touching], atol=1e-12)
    assert np.all(got[~touching] > 0) and np.all(got[~touching] <= exact[~touching] + 1e-12)
    assert touching.sum() > 30 and (~touching).sum() > 100
    one = segment_point_distance_m(np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[2.0, 1, 0]]))
    np.testing.assert_allclose(one, [np.sqrt(2)])
