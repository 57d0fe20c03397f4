"""Calibration as the first paper does it, on synthetic correspondences and on rendered images with a
known camera: DLT, bundle adjustment on a 3D rig, planar cv2 for comparison, extrinsics, validation, and
the degenerate inputs that must be refused (``app.vision.calibration``, ``app.vision.extrinsics``)."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.problems import InputError
from app.geometry.registration import register_points
from app.geometry.transforms import T_from_xyzabc, apply, inv, make_T
from app.vision.bundles import calibration_rig, tag_grid
from app.vision.calibration import Correspondences, calibrate_planar, calibrate_rig, dlt, find_correspondences
from app.vision.camera import Camera
from app.vision.extrinsics import (
    calibrate_extrinsics,
    calibrate_extrinsics_placements,
    observe_marker,
    validation_residual_mm,
)
from app.vision.marker_alignment import PlaneTag, align_marker
from app.vision.tags import TagDetector
from bench.calibration import SMALL_CORNERS, SMALL_MARKER, T_BASE_CAMERA, error_at_mm, marker_image, pinpointed
from sim.fiducials import bundle_quads
from sim.render import Renderer, Scene
from tests.vision.conftest import IMAGING, FloorMarker

RIG = calibration_rig()
RIG_CORNERS = np.vstack([t.corners_bundle() for t in RIG.tags])
# Views of the rig (T_camera_rig as xyz metres, abc degrees): all of it in view, from several sides.
RIG_VIEWS = [
    ((0.0, 0.0, 0.75), (0, 0, 0)),
    ((0.1, 0.05, 0.8), (10, 15, 5)),
    ((-0.1, -0.05, 0.8), (-10, -15, -5)),
    ((0.05, -0.08, 0.7), (20, 5, -10)),
    ((-0.05, 0.08, 0.9), (-15, 20, 8)),
    ((0.0, 0.1, 0.65), (5, -20, 12)),
    ((0.12, 0.0, 0.85), (-5, 25, -3)),
    ((-0.12, 0.0, 0.8), (8, -25, 3)),
]


def _assert_recovers(found: Camera, truth: Camera) -> None:
    """The issue's tolerance: focal lengths within 0.5 %, principal point within 2 px."""
    assert abs(found.fx / truth.fx - 1) < 0.005 and abs(found.fy / truth.fy - 1) < 0.005
    assert np.hypot(found.cx - truth.cx, found.cy - truth.cy) < 2.0


def test_dlt_recovers_K_and_pose_exactly(camera: Camera) -> None:
    T_camera_rig = T_from_xyzabc((0.02, 0.01, 0.9), (5, 10, 3))
    K, T = dlt(RIG_CORNERS, camera.ideal().project(apply(T_camera_rig, RIG_CORNERS)))
    np.testing.assert_allclose(K, camera.K, atol=1e-6)
    np.testing.assert_allclose(T, T_camera_rig, atol=1e-9)


def test_bundle_adjustment_at_0_2_px_corner_noise(camera: Camera) -> None:
    rng = np.random.default_rng(0)
    views = [
        Correspondences(
            RIG_CORNERS,
            camera.project(apply(T_from_xyzabc(xyz, abc), RIG_CORNERS)) + rng.normal(0, 0.2, (len(RIG_CORNERS), 2)),
            tuple(t.id for t in RIG.tags),
            f"view{i}",
        )
        for i, (xyz, abc) in enumerate(RIG_VIEWS)
    ]
    result = calibrate_rig(views, camera.width, camera.height)
    _assert_recovers(result.camera, camera)
    assert result.rms_px < 0.3
    assert result.images_used == [f"view{i}" for i in range(8)]
    assert 0 < result.std["fx"] < 2.0 and 0 < result.std["k1"] < 0.01
    np.testing.assert_allclose(result.T_camera_bundle[3][:3, 3], RIG_VIEWS[3][0], atol=2e-3)


@pytest.fixture(scope="module")
def rig_images(renderer: Renderer) -> list[np.ndarray]:
    scene = Scene(bundle_quads(RIG, np.eye(4)), 90)
    return [renderer.render(scene, T_from_xyzabc(xyz, abc), IMAGING, seed=i) for i, (xyz, abc) in enumerate(RIG_VIEWS)]


def test_rig_calibration_from_rendered_images(camera: Camera, rig_images: list[np.ndarray]) -> None:
    detector = TagDetector()
    views = [find_correspondences(image, RIG, detector, f"rig{i}.png") for i, image in enumerate(rig_images)]
    progress: list[float] = []
    result = calibrate_rig(views, camera.width, camera.height, progress.append)
    _assert_recovers(result.camera, camera)
    assert result.rms_px < 0.3
    assert progress == sorted(progress) and progress[-1] == pytest.approx(0.9)
    np.testing.assert_allclose(result.camera.dist[:2], camera.dist[:2], atol=0.01)


def test_planar_calibration_with_opencv_for_comparison(camera: Camera, renderer: Renderer) -> None:
    board = tag_grid("board", 5, 7, 0.05, 0.07, first_id=300)
    scene = Scene(bundle_quads(board, np.eye(4), board_margin_m=0.01), 90)
    poses = [
        ((0, 0, 0.7), (0, 0, 0)),
        ((0.05, 0, 0.75), (0, 30, 0)),
        ((-0.05, 0, 0.75), (0, -30, 0)),
        ((0, 0.04, 0.75), (0, 0, 30)),
        ((0, -0.04, 0.75), (0, 0, -30)),
        ((0.03, 0.03, 0.8), (20, 20, 20)),
    ]
    detector = TagDetector()
    views = [
        find_correspondences(renderer.render(scene, T_from_xyzabc(xyz, abc), IMAGING, seed=i), board, detector)
        for i, (xyz, abc) in enumerate(poses)
    ]
    result = calibrate_planar(views, camera.width, camera.height)
    _assert_recovers(result.camera, camera)
    assert result.rms_px < 0.3 and result.std["fx"] > 0


def test_too_few_images_and_coplanar_rigs_are_refused(camera: Camera, rig_images: list[np.ndarray]) -> None:
    detector = TagDetector()
    views = [find_correspondences(image, RIG, detector) for image in rig_images[:2]]
    with pytest.raises(InputError, match="at least 3"):
        calibrate_rig(views, camera.width, camera.height)
    blank = np.full((camera.height, camera.width), 90, np.uint8)
    assert find_correspondences(blank, RIG, detector) is None
    with pytest.raises(InputError, match="at least 3"):
        calibrate_rig([*views, None], camera.width, camera.height)
    flat = RIG_CORNERS[:36]  # the left plane only
    uv = camera.ideal().project(apply(T_from_xyzabc((0, 0, 0.8), (0, 0, 0)), flat))
    with pytest.raises(InputError, match="coplanar"):
        dlt(flat, uv)
    with pytest.raises(InputError, match="3D rig"):
        calibrate_rig([Correspondences(flat, uv, ())] * 3, camera.width, camera.height)


def test_extrinsics_and_validation_under_a_millimetre(camera: Camera, floor_marker: FloorMarker) -> None:
    marker, corners, T_base_camera = floor_marker.marker, floor_marker.corners, floor_marker.T_base_camera
    T_base_marker = floor_marker.on_floor(1.5, -0.2)
    T_base_marker_new = floor_marker.on_floor(1.4, 0.0, 0.05) @ T_from_xyzabc((0, 0, 0), (25, 8, -5))
    X_base = floor_marker.pinpointed(T_base_marker, 2e-4, seed=1)
    result = calibrate_extrinsics(floor_marker.image(T_base_marker), camera, marker, X_base, corners)
    assert result.reprojection_rms_px < 0.2
    assert 0.1 < result.registration_rms_mm < 0.6  # the pinpoint noise, 0.2 mm per axis
    # The calibrated T_base_camera maps what the camera sees in its workspace to within 1 mm.
    seen = apply(inv(T_base_camera) @ T_base_marker_new, corners)
    error_mm = np.linalg.norm(apply(result.T_base_camera, seen) - apply(T_base_camera, seen), axis=1) * 1e3
    assert np.sqrt(np.mean(error_mm**2)) < 1.0
    assert np.linalg.norm(result.T_base_camera[:3, 3] - T_base_camera[:3, 3]) < 5e-3
    # Validation at a new marker pose (paper eq. 2).
    new_image = floor_marker.image(T_base_marker_new, seed=2)
    X_base_new = floor_marker.pinpointed(T_base_marker_new, 2e-4, seed=3)
    assert validation_residual_mm(new_image, camera, result.T_base_camera, marker, X_base_new, corners) < 1.0
    # A wrong extrinsic calibration shows: 5 mm off gives a residual of about 5 mm.
    shifted = make_T(t=(0.005, 0, 0)) @ result.T_base_camera
    assert 4.0 < validation_residual_mm(new_image, camera, shifted, marker, X_base_new, corners) < 6.0


def test_extrinsics_refuses_degenerate_input(camera: Camera, floor_marker: FloorMarker) -> None:
    marker, corners = floor_marker.marker, floor_marker.corners
    T_base_marker = floor_marker.on_floor(1.5, -0.2)
    image = floor_marker.image(T_base_marker)
    X_base = floor_marker.pinpointed(T_base_marker, 2e-4, seed=1)
    with pytest.raises(InputError, match="at least 4"):
        calibrate_extrinsics(image, camera, marker, X_base[:3], corners[:3])
    line = np.outer(np.linspace(0, 0.5, 5), [1.0, 0.0, 0.0])
    with pytest.raises(InputError, match="collinear"):
        calibrate_extrinsics(image, camera, marker, apply(T_base_marker, line), line)
    blank = np.full((camera.height, camera.width), 90, np.uint8)
    with pytest.raises(InputError, match="not seen"):
        calibrate_extrinsics(blank, camera, marker, X_base, corners)
    with pytest.raises(InputError, match="not planar"):
        calibrate_extrinsics(image, camera, RIG, X_base, corners)
    with pytest.raises(InputError, match="not seen"):
        validation_residual_mm(blank, camera, floor_marker.T_base_camera, marker, X_base, corners)


# The small extrinsic calibration marker of ``bench.calibration``: 4 tags of 60 mm, 80 mm apart (140 mm
# across), about 1.1 m from the camera, at three placements over the view and a fourth for validation
# (T_camera_marker: xyz m, abc deg).
SMALL_PLACEMENTS = [
    ((-0.3, -0.15, 1.1), (20, -35, 10)),
    ((0.3, 0.1, 1.1), (-15, 30, -20)),
    ((0.0, 0.2, 1.05), (40, 10, 5)),
]
SMALL_VALIDATION = ((0.15, -0.2, 1.15), (-30, -20, 15))


@pytest.fixture(scope="module")
def small_marker_images(renderer: Renderer) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(T_base_marker, image)`` of the small marker at each of ``SMALL_PLACEMENTS``, then at
    ``SMALL_VALIDATION``, with sensor noise and defocus."""
    images = []
    for seed, xyz_abc in zip((0, 1, 2, 9), [*SMALL_PLACEMENTS, SMALL_VALIDATION], strict=True):
        T_base_marker = T_BASE_CAMERA @ T_from_xyzabc(*xyz_abc)
        images.append((T_base_marker, marker_image(renderer, T_base_marker, seed)))
    return images


def test_several_placements_of_a_small_marker_validate_under_0_9_mm(
    camera: Camera, small_marker_images: list[tuple[np.ndarray, np.ndarray]]
) -> None:
    """One placement of a 140 mm marker pinpointed to 0.2 mm leaves its tilt uncertain by about 1 mrad:
    1.1 mm at the validation placement (the paper's eq. 2), and still over 0.9 mm with the image's corners
    from every edge of the tags (1.0 mm with them exact). Three placements, adjusted together, reach the
    residual the true extrinsics give (the pinpoint and corner noise of the validation itself)."""
    rng = np.random.default_rng(6)
    placements = [pinpointed(T, image, rng) for T, image in small_marker_images[:3]]
    validation = pinpointed(*small_marker_images[3], rng)
    T_base_validation = small_marker_images[3][0]

    def residual_mm(T: np.ndarray, align: bool = True) -> float:
        X_base, X_marker = validation.X_base, validation.X_marker
        return validation_residual_mm(validation.gray, camera, T, SMALL_MARKER, X_base, X_marker, align=align)

    floor_mm = residual_mm(T_BASE_CAMERA)
    assert 0.25 < floor_mm < 0.5  # 0.2 mm per axis of pinpoint noise: 0.35 mm
    one = calibrate_extrinsics_placements(placements[:1], camera, SMALL_MARKER)
    assert one.placements == 1 and 0.1 < one.registration_rms_mm < 0.6
    # One placement: the paper's composition, inv(T_camera_marker @ T_marker_base).
    view = observe_marker(placements[0].gray, camera, SMALL_MARKER, TagDetector())
    T_marker_base = register_points(placements[0].X_base, SMALL_CORNERS).T_to_from
    np.testing.assert_allclose(one.T_base_camera, inv(view.T_camera_marker @ T_marker_base), atol=1e-9)
    # The detector's corners (as plain OpenCV) and the aligned ones alike: bound by the pinpoints.
    plain = calibrate_extrinsics_placements(placements[:1], camera, SMALL_MARKER, align=False)
    assert residual_mm(plain.T_base_camera, align=False) > 1.0
    assert residual_mm(one.T_base_camera) > 0.9 and error_at_mm(one.T_base_camera, T_base_validation) > 0.9
    T_camera_marker = inv(T_BASE_CAMERA) @ small_marker_images[0][0]
    assert error_at_mm(inv(T_camera_marker @ T_marker_base), T_base_validation) > 0.9
    three = calibrate_extrinsics_placements(placements, camera, SMALL_MARKER)
    assert three.placements == 3 and three.reprojection_rms_px < 0.2
    assert residual_mm(three.T_base_camera) < min(0.9, floor_mm + 0.1)
    assert error_at_mm(three.T_base_camera, T_base_validation) < 0.3  # 1.1 mm from one placement
    assert np.linalg.norm(three.T_base_camera[:3, 3] - T_BASE_CAMERA[:3, 3]) < 1.5e-3
    with pytest.raises(InputError, match="at least one"):
        calibrate_extrinsics_placements([], camera, SMALL_MARKER)


def test_one_image_of_a_small_marker_validates_under_0_9_mm_with_each_corner_pinpointed_4_times(
    camera: Camera, small_marker_images: list[tuple[np.ndarray, np.ndarray]]
) -> None:
    """What a user can do with one image of the 140 mm marker: pinpoint each corner 4 times (0.2 mm each,
    0.1 mm on average), so that the tilt is known to about 0.5 mrad, with the image's corners from every
    edge of the tags (the default); each placement then validates under 0.9 mm (eq. 2)."""
    rng = np.random.default_rng(8)
    validation = pinpointed(*small_marker_images[3], rng)
    for T_base_marker, image in small_marker_images[:3]:
        placement = pinpointed(T_base_marker, image, rng, touches=4)
        result = calibrate_extrinsics(image, camera, SMALL_MARKER, placement.X_base, placement.X_marker)
        assert 0.1 < result.registration_rms_mm < 0.4 and result.reprojection_rms_px < 0.2
        residual_mm = validation_residual_mm(
            validation.gray, camera, result.T_base_camera, SMALL_MARKER, validation.X_base, validation.X_marker
        )
        assert residual_mm < 0.9


def test_aligned_edges_place_the_small_marker_s_corners_within_0_01_px(
    camera: Camera, small_marker_images: list[tuple[np.ndarray, np.ndarray]]
) -> None:
    """The detector's corners of the small marker are 0.02-0.03 px off (ideal pixels); aligned to every
    edge of the tags' known images, 0.003-0.008 px. An image without the marker aligns to nothing."""
    detector = TagDetector()
    for T_base_marker, image in small_marker_images:
        T_camera_marker = inv(T_BASE_CAMERA) @ T_base_marker
        errors_px = []
        for align in (False, True):
            view = observe_marker(image, camera, SMALL_MARKER, detector, align)
            truth = camera.ideal().project(apply(T_camera_marker, view.object_points))
            errors_px.append(np.sqrt(np.mean(np.sum((view.ideal_points - truth) ** 2, axis=1))))
        assert errors_px[1] < 0.01 and errors_px[1] < errors_px[0] / 2.5
    tags = [PlaneTag(t.id, t.size_m, t.T_bundle_tag[:2, [0, 1, 3]]) for t in SMALL_MARKER.tags]
    H = camera.K @ inv(T_BASE_CAMERA)[:3] @ small_marker_images[0][0][:, [0, 1, 3]]
    blank = np.full((camera.height, camera.width), 90, np.uint8)
    assert align_marker(blank, tags, H, SMALL_CORNERS[:, :2]) is None
