"""The camera model: projection against OpenCV, undistortion round trip, the JSON format."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from app.core.problems import InputError
from app.vision.camera import Camera


def _points(n: int = 200) -> np.ndarray:
    rng = np.random.default_rng(1)
    return np.column_stack((rng.uniform(-0.6, 0.6, n), rng.uniform(-0.45, 0.45, n), rng.uniform(0.8, 1.5, n)))


def test_project_matches_opencv(camera: Camera) -> None:
    points = _points()
    expected = cv2.projectPoints(points, np.zeros(3), np.zeros(3), camera.K, camera.dist)[0].reshape(-1, 2)
    np.testing.assert_allclose(camera.project(points), expected, atol=1e-9)


def test_points_behind_the_camera_do_not_project(camera: Camera) -> None:
    uv = camera.project([[0.1, 0.1, -1.0], [0.1, 0.1, 1.0]])
    assert np.all(np.isnan(uv[0])) and np.all(np.isfinite(uv[1]))


def test_undistort_inverts_projection_to_the_image_corners(camera: Camera) -> None:
    points = _points()
    xy = camera.undistort_normalized(camera.project(points))
    np.testing.assert_allclose(xy, points[:, :2] / points[:, 2:], atol=1e-9)
    ideal = camera.undistort_pixels(camera.project(points))
    np.testing.assert_allclose(ideal, camera.ideal().project(points), atol=1e-6)


def test_json_round_trip(camera: Camera) -> None:
    again = Camera.from_json(camera.to_json())
    np.testing.assert_array_equal(again.K, camera.K)
    np.testing.assert_array_equal(again.dist, camera.dist)
    assert (again.width, again.height) == (1280, 960)


@pytest.mark.parametrize(
    ("change", "loc"),
    [
        ({"K": [[1, 0], [0, 1]]}, ["K"]),
        ({"K": [[-5, 0, 1], [0, 5, 1], [0, 0, 1]]}, ["K"]),
        ({"dist": [0.1, 0.2]}, ["dist"]),
        ({"width": 0}, ["width"]),
        ({"height": "960"}, ["height"]),
    ],
)
def test_bad_camera_json_says_where(camera: Camera, change: dict, loc: list) -> None:
    with pytest.raises(InputError) as info:
        Camera.from_json({**camera.to_json(), **change})
    assert [p.as_dict()["loc"] for p in info.value.problems] == [loc]


def test_camera_json_that_is_not_json() -> None:
    with pytest.raises(InputError):
        Camera.from_json("{K: ")
