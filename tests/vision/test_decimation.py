"""Adaptive quad decimation: the policy on its own, then a camera's frame stream through the estimator, whose
poses must equal those found at the base decimation while the search gets coarser."""

from __future__ import annotations

import numpy as np
import pytest

from app.geometry.transforms import T_from_xyzabc, inv
from app.vision.camera import Camera
from app.vision.decimation import AdaptiveDecimation, shortest_side_px
from app.vision.pipeline import FramePoseEstimator
from app.vision.tags import TagDetection
from sim.fiducials import tag_quad
from sim.render import Renderer, Scene
from sim.robot_client import WALL_TAG_SIZE_M, tag_wall_frames, wall_tag_poses
from tests.vision.conftest import IMAGING


def square(tag_id: int, side_px: float) -> TagDetection:
    corners = np.array([[0.0, side_px], [side_px, side_px], [side_px, 0.0], [0.0, 0.0]]) + 100.0
    return TagDetection(tag_id, corners)


class FakeDetector:
    """Finds tags of the given sizes (px), except those under 20 px in the decimated image."""

    def __init__(self, sides_px: dict[int, float]) -> None:
        self.sides_px = sides_px
        self.asked: list[float] = []

    def __call__(self, decimate: float) -> list[TagDetection]:
        self.asked.append(decimate)
        return [square(i, s) for i, s in self.sides_px.items() if s / decimate >= 20.0]


def test_shortest_side_of_a_sheared_quad() -> None:
    corners = np.array([[0.0, 0.0], [30.0, 0.0], [40.0, 50.0], [0.0, 40.0]])
    assert shortest_side_px(TagDetection(1, corners)) == pytest.approx(30.0)


def test_large_tags_are_searched_coarsely_and_every_tenth_frame_at_base() -> None:
    policy, detect = AdaptiveDecimation(base=2.0), FakeDetector({1: 130.0, 2: 100.0})
    for _ in range(21):
        found, _ = policy.detect(detect)
        assert [d.id for d in found] == [1, 2]
    # 100 px // 20 px = 5: the first frame at base, then 5 until the tenth after the last base frame.
    assert detect.asked == [2.0] + [5.0] * 9 + [2.0] + [5.0] * 9 + [2.0]


def test_small_tags_keep_the_base_and_the_coarsest_is_bounded() -> None:
    small, large = AdaptiveDecimation(base=2.0), AdaptiveDecimation(base=2.0, max_decimate=4)
    small.observe([square(1, 40.0)], 2.0)
    large.observe([square(1, 900.0)], 2.0)
    assert small.decimation() == 2.0 and large.decimation() == 4.0
    large.observe([], 4.0)
    assert large.decimation() == 2.0  # nothing in view: search in full detail


def test_a_tag_lost_at_coarse_decimation_is_searched_again_at_base() -> None:
    policy, detect = AdaptiveDecimation(base=2.0), FakeDetector({1: 130.0, 2: 100.0})
    policy.detect(detect)
    detect.sides_px[2] = 60.0  # the robot backed away: tag 2 is too small at 5 (12 px) but not at 2 (30 px)
    found, decimate = policy.detect(detect)
    assert [d.id for d in found] == [1, 2] and decimate == 2.0
    assert detect.asked == [2.0, 5.0, 2.0]
    assert policy.decimation() == 3.0  # 60 px // 20 px


def test_full_every_one_is_always_base() -> None:
    policy, detect = AdaptiveDecimation(base=2.0, full_every=1), FakeDetector({1: 300.0})
    for _ in range(3):
        policy.detect(detect)
    assert detect.asked == [2.0, 2.0, 2.0]


CAMERA = Camera.from_intrinsics(1000.0, 1000.0, 640.0, 480.0, 1280, 960)
WALL_TAG_POSES = wall_tag_poses()


def _errors(T_estimated: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation (degrees) error of a pose."""
    cos = (np.trace(T_estimated[:3, :3].T @ T_true[:3, :3]) - 1) / 2
    return float(np.linalg.norm(T_estimated[:3, 3] - T_true[:3, 3])), float(np.degrees(np.arccos(min(1.0, cos))))


def test_stream_poses_are_as_good_as_the_base_decimations() -> None:
    """Twelve frames of the load benchmark's tag wall: the same six tags in every frame, poses as close to
    the truth as at the base decimation, with the frames between base ones searched at 3 or coarser."""
    frames = tag_wall_frames(CAMERA, 12, seed=5)
    estimator = FramePoseEstimator(CAMERA, WALL_TAG_SIZE_M)
    stream = AdaptiveDecimation(base=2.0)
    used, errors = [], {"base": [], "adaptive": []}
    for jpeg, T_camera_world in frames:
        base, adaptive = estimator.process(jpeg), estimator.process(jpeg, stream)
        used.append(adaptive.decimate)
        assert [t.id for t in adaptive.tags] == [t.id for t in base.tags] == sorted(WALL_TAG_POSES)
        for name, frame in (("base", base), ("adaptive", adaptive)):
            errors[name] += [_errors(t.T_camera_tag, T_camera_world @ WALL_TAG_POSES[t.id]) for t in frame.tags]
    base_errors, adaptive_errors = np.array(errors["base"]), np.array(errors["adaptive"])
    assert np.all(adaptive_errors.mean(axis=0) <= 1.1 * base_errors.mean(axis=0))
    assert np.all(adaptive_errors.max(axis=0) <= 1.25 * base_errors.max(axis=0))
    assert adaptive_errors[:, 0].max() < 1e-3 and adaptive_errors[:, 1].max() < 0.5
    assert used[0] == 2.0 and used[10] == 2.0 and all(d >= 3.0 for d in used[1:10])


def test_a_receding_tag_stays_found() -> None:
    """A tag at 0.6 m, then suddenly at 2.4 m (a quarter of the size): the coarse search misses it, the
    re-search at base finds it in the same frame."""
    renderer = Renderer(CAMERA)
    estimator, stream = FramePoseEstimator(CAMERA, 0.1), AdaptiveDecimation(base=2.0)
    for distance_m in (0.6, 0.6, 2.4, 2.4):
        T_world_camera = T_from_xyzabc((0.0, 0.0, -distance_m), (0.0, 0.0, 0.0))
        image = renderer.render(Scene([tag_quad(3, 0.1, np.eye(4))], 140.0), inv(T_world_camera), IMAGING)
        frame = estimator.process(image, stream)
        assert [t.id for t in frame.tags] == [3]
        assert abs(frame.tags[0].T_camera_tag[2, 3] - distance_m) < 0.01 * distance_m
    assert stream.decimation() == 2.0  # 2.4 m: a 42 px tag
