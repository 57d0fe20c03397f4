"""Rigid registration (Kabsch): exact recovery, least squares under noise, refused degenerate sets."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.problems import InputError
from app.geometry.registration import register_points
from app.geometry.transforms import T_from_xyzabc, apply, inv, rotation_angle_rad


def test_recovers_the_transform_exactly() -> None:
    T_to_from = T_from_xyzabc((0.5, -1.2, 0.3), (120, -30, 45))
    points = np.random.default_rng(0).uniform(-1, 1, (6, 3))
    result = register_points(points, apply(T_to_from, points))
    np.testing.assert_allclose(result.T_to_from, T_to_from, atol=1e-12)
    assert result.rms_m < 1e-12


def test_least_squares_under_noise_with_four_coplanar_points() -> None:
    T_to_from = T_from_xyzabc((1.0, 0.2, 0.0), (90, 0, 180))
    square = np.array([[0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0], [0, 0.5, 0]], float)
    noisy = apply(T_to_from, square) + np.random.default_rng(1).normal(0, 2e-4, (4, 3))
    result = register_points(square, noisy)
    assert np.linalg.norm(result.T_to_from[:3, 3] - T_to_from[:3, 3]) < 1e-3
    assert rotation_angle_rad(result.T_to_from[:3, :3], T_to_from[:3, :3]) < 2e-3
    assert result.rms_m == pytest.approx(np.sqrt(np.mean(result.residuals_m**2)))
    # Swapping the sets gives the inverse.
    np.testing.assert_allclose(register_points(noisy, square).T_to_from, inv(result.T_to_from), atol=1e-9)


def test_a_mirror_image_is_not_a_rotation() -> None:
    points = np.random.default_rng(2).uniform(-1, 1, (8, 3))
    mirrored = points * [1, 1, -1]
    result = register_points(points, mirrored)
    assert np.linalg.det(result.T_to_from[:3, :3]) == pytest.approx(1.0)
    assert result.rms_m > 0.1


@pytest.mark.parametrize(
    ("points_from", "match"),
    [
        (np.zeros((3, 3)) + np.eye(3), "at least 4"),
        (np.outer(np.linspace(0, 1, 5), [1, 2, 3]), "collinear"),
        (np.ones((5, 3)), "collinear"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 0]]), "finite"),
    ],
)
def test_degenerate_point_sets_are_refused(points_from: np.ndarray, match: str) -> None:
    with pytest.raises(InputError, match=match):
        register_points(points_from, points_from + 1.0)


def test_mismatched_shapes_are_refused() -> None:
    with pytest.raises(InputError, match="N x 3"):
        register_points(np.zeros((4, 3)), np.zeros((5, 3)))
