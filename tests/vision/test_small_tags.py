"""The small-tag second look (``app.vision.small_tags``, ``TagDetector(second_look=True)``) on a rendered
frame with a tag 15 px on a side that AprilTag 3 misses at decimate 2 and finds at decimate 1."""

from __future__ import annotations

import numpy as np
import pytest

from app.geometry.transforms import T_from_xyzabc, apply
from app.vision.camera import Camera
from app.vision.small_tags import candidate_boxes
from app.vision.tags import TagDetector, tag_corners
from sim.fiducials import plain_quad, tag_quad
from sim.render import Imaging, Renderer, Scene

CAMERA = Camera.from_intrinsics(1050.0, 1040.0, 652.0, 471.0, 1280, 960)
SMALL_ID, SMALL_SIZE_M = 7, 0.056
LARGE_ID = 12
T_CAMERA_SMALL = T_from_xyzabc((-0.588, 0.392, 3.92), (30, 15, 10))  # 15 px on a side
T_CAMERA_LARGE = T_from_xyzabc((0.3, 0.0, 1.5), (0, 20, 0))


@pytest.fixture(scope="module")
def frame() -> np.ndarray:
    wall = plain_quad(np.array([[-9, -7, 9.0], [9, -7, 9.0], [9, 7, 9.0], [-9, 7, 9.0]]), 120)
    quads = [wall, tag_quad(SMALL_ID, SMALL_SIZE_M, T_CAMERA_SMALL), tag_quad(LARGE_ID, 0.2, T_CAMERA_LARGE)]
    return Renderer(CAMERA).render(Scene(quads, 100), np.eye(4), Imaging(noise_sigma=2.0, defocus_sigma_px=0.8), seed=1)


def test_second_look_finds_what_decimate_2_misses_as_decimate_1_does(frame: np.ndarray) -> None:
    assert [d.id for d in TagDetector(decimate=2.0).detect(frame)] == [LARGE_ID]
    full = {d.id: d for d in TagDetector(decimate=1.0).detect(frame)}
    looked = {d.id: d for d in TagDetector(decimate=2.0, second_look=True).detect(frame)}
    assert sorted(looked) == sorted(full) == [SMALL_ID, LARGE_ID]
    truth = CAMERA.project(apply(T_CAMERA_SMALL, tag_corners(SMALL_SIZE_M)))
    assert np.abs(looked[SMALL_ID].corners_px - truth).max() < 0.6
    np.testing.assert_allclose(looked[SMALL_ID].corners_px, full[SMALL_ID].corners_px, atol=0.05)


def test_candidates_are_small_blobs_no_found_tag_covers(frame: np.ndarray) -> None:
    large = CAMERA.project(apply(T_CAMERA_LARGE, tag_corners(0.2)))
    small_centre = CAMERA.project(apply(T_CAMERA_SMALL, np.zeros((1, 3))))[0]
    boxes = candidate_boxes(frame, [large])
    assert len(boxes) == 1
    x0, y0, x1, y1 = boxes[0]
    assert x0 < small_centre[0] < x1 and y0 < small_centre[1] < y1 and x1 - x0 < 80 and y1 - y0 < 80
    assert candidate_boxes(np.full_like(frame, 120), []) == []
