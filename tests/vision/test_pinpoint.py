"""Pinpointed corners (``app.vision.small_tags.pinpointed``, ``TagDetector(pinpoint=True)``): a tag found by a
coarse search is found again at decimate 1 on a crop around it. On rendered block-marker tags (56 mm, 0.8-1.6 m
from the distorted camera, tilted, noisy, defocused) its corners and pose are as a whole-image search at
decimate 1 gives them, where the coarse search alone puts a corner pixels off."""

from __future__ import annotations

import numpy as np
import pytest

from app.geometry.transforms import T_from_xyzabc, apply
from app.vision.pipeline import FramePoseEstimator
from app.vision.small_tags import pinpoint_decimate, pinpointed
from app.vision.tags import TagDetector, tag_corners
from sim.fiducials import plain_quad, tag_quad
from sim.render import Imaging, Renderer, Scene
from tests.vision.conftest import FIREFLY

SIZE_M = 0.056  # a block marker's tag
QUADRANTS = ((-0.25, -0.15), (0.25, -0.15), (-0.25, 0.15), (0.25, 0.15))  # x / z, y / z of each tag's centre


@pytest.fixture(scope="module")
def views() -> list[tuple[np.ndarray, dict[int, np.ndarray]]]:
    """Six frames of four tags each (random range, turn and tilt, seeded) and each tag's ``T_camera_tag``."""
    rng, renderer = np.random.default_rng(3), Renderer(FIREFLY)
    views = []
    for k in range(6):
        wall = plain_quad(np.array([[-9, -7, 5.0], [9, -7, 5.0], [9, 7, 5.0], [-9, 7, 5.0]]), 120)
        truth = {}
        for j, (x, y) in enumerate(QUADRANTS):
            z = rng.uniform(0.8, 1.6)
            angles = (rng.uniform(-180, 180), rng.uniform(-45, 45), rng.uniform(-45, 45))
            truth[10 * k + j] = T_from_xyzabc((x * z, y * z, z), angles)
        scene = Scene([wall, *(tag_quad(i, SIZE_M, T) for i, T in truth.items())], 100)
        image = renderer.render(scene, np.eye(4), Imaging(noise_sigma=2.0, defocus_sigma_px=0.8), seed=k)
        views.append((image, truth))
    return views


def _corner_errors_px(detector: TagDetector, views: list) -> dict[int, float]:
    """Per tag found: its worst corner's distance (px) from the rendered truth."""
    errors = {}
    for image, truth in views:
        for d in detector.detect(image):
            errors[d.id] = float(
                np.linalg.norm(d.corners_px - FIREFLY.project(apply(truth[d.id], tag_corners(SIZE_M))), axis=1).max()
            )
    return errors


def test_pinpointed_corners_are_decimate_1s(views: list) -> None:
    full = _corner_errors_px(TagDetector(decimate=1.0), views)
    coarse = _corner_errors_px(TagDetector(decimate=4.0), views)
    pinpointed_errors = _corner_errors_px(TagDetector(decimate=4.0, pinpoint=True), views)
    assert sorted(pinpointed_errors) == sorted(coarse) and len(coarse) >= 12  # pinpointing finds nothing new
    assert max(coarse.values()) > 1.0  # the coarse search alone misplaces a corner by more than a pixel
    assert max(pinpointed_errors.values()) < 0.12
    assert np.mean(list(pinpointed_errors.values())) < 0.07
    for tag_id, error_px in pinpointed_errors.items():
        assert error_px == pytest.approx(full[tag_id], abs=0.01)


def test_pinpointed_poses_are_within_a_few_millimetres(views: list) -> None:
    coarse = FramePoseEstimator(FIREFLY, SIZE_M, decimate=4.0)
    pinpointing = FramePoseEstimator(FIREFLY, SIZE_M, decimate=4.0, pinpoint=True)
    errors_mm: dict[str, list[float]] = {"coarse": [], "pinpointed": []}
    for image, truth in views:
        for name, estimator in (("coarse", coarse), ("pinpointed", pinpointing)):
            for tag in estimator.process(image).tags:
                errors_mm[name].append(float(np.linalg.norm(tag.T_camera_tag[:3, 3] - truth[tag.id][:3, 3])) * 1e3)
    assert max(errors_mm["coarse"]) > 5.0
    assert max(errors_mm["pinpointed"]) < 2.5 and np.mean(errors_mm["pinpointed"]) < 0.8


def test_a_tag_the_crop_does_not_show_is_kept_as_found() -> None:
    image = np.full((200, 200), 200, np.uint8)
    detection = {"id": 7, "hamming": 0, "margin": 50.0}
    corners = np.array([[60.0, 140.0], [140.0, 140.0], [140.0, 60.0], [60.0, 60.0]])
    crops: list[tuple[int, int]] = []

    def detect_full(crop: np.ndarray) -> list[dict]:
        crops.append(crop.shape)
        return [{"id": 8, "lb-rb-rt-lt": corners - 30.0}]  # another tag

    kept, kept_corners = pinpointed(image, detection, corners, detect_full)
    assert kept is detection and kept_corners is corners
    assert crops == [(129, 129)]  # the 80 px tag and 24 px (a quarter of it, plus 4) on each side, ends included


@pytest.mark.parametrize(
    ("side_px", "search_decimate", "decimate"),
    [(20.0, 4.0, 1.0), (95.0, 4.0, 1.0), (100.0, 4.0, 2.0), (150.0, 4.0, 3.0), (400.0, 4.0, 4.0), (150.0, 2.0, 2.0)],
)
def test_a_large_tag_is_pinpointed_at_the_decimation_that_keeps_it_48_px(
    side_px: float, search_decimate: float, decimate: float
) -> None:
    corners = np.array([[0.0, side_px], [side_px, side_px], [side_px, 0.0], [0.0, 0.0]]) + 10.0
    assert pinpoint_decimate(corners, search_decimate) == decimate  # the search's own: left as it was found
