"""The base's pose in the building frame from surveyed markers (paper eq. 3), fused over markers."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.problems import InputError
from app.geometry.transforms import T_from_xyzabc, inv, make_T, rotation_angle_rad
from app.vision.building import (
    MarkerSighting,
    SurveyedMarker,
    building_pose_of_base,
    fuse_building_pose,
    surveyed_sightings,
)
from app.vision.bundles import building_marker
from app.vision.camera import Camera
from app.vision.pipeline import FramePoseEstimator
from sim.fiducials import bundle_quads
from sim.render import Imaging, Renderer, Scene

# Two markers on a wall (the building's x-z plane at y = 4 m), facing the robot; tags' z into the wall.
WALL = np.column_stack(((1.0, 0, 0), (0, 0, -1.0), (0, 1.0, 0)))
MARKERS = {
    "north-a": (building_marker("north-a", 0), make_T(WALL, (-0.6, 4.0, 1.2))),
    "north-b": (building_marker("north-b", 4), make_T(WALL, (0.9, 4.0, 1.0))),
}
T_BUILDING_BASE = T_from_xyzabc((0.1, 1.2, 0.0), (93, 0, 0))  # the base's x axis towards the wall
# The camera on the base: 0.8 m up, looking along the base's x axis, 5 degrees down.
T_BASE_CAMERA = make_T(np.column_stack(((0, -1.0, 0), (0, 0, -1.0), (1.0, 0, 0))), (0.2, 0.0, 0.8)) @ T_from_xyzabc(
    (0, 0, 0), (0, 0, -5)
)


@pytest.fixture(scope="module")
def sightings(camera: Camera, renderer: Renderer) -> list[MarkerSighting]:
    quads = [q for bundle, T in MARKERS.values() for q in bundle_quads(bundle, T)]
    T_camera_building = inv(T_BUILDING_BASE @ T_BASE_CAMERA)
    image = renderer.render(Scene(quads, 90), T_camera_building, Imaging(noise_sigma=1.5, defocus_sigma_px=0.6))
    frame = FramePoseEstimator(camera, 0.276, [b for b, _ in MARKERS.values()]).process(image)
    assert sorted(p.name for p in frame.bundles) == ["north-a", "north-b"]
    surveyed = [SurveyedMarker(name, T) for name, (_, T) in MARKERS.items()]
    found = surveyed_sightings(frame.bundles, [*surveyed, SurveyedMarker("elsewhere", np.eye(4))])
    assert [s.name for s in found] == [p.name for p in frame.bundles]
    return found


def test_equation_3_inverts_the_chain() -> None:
    T_camera_marker = inv(T_BASE_CAMERA) @ inv(T_BUILDING_BASE) @ MARKERS["north-a"][1]
    T = building_pose_of_base(T_BASE_CAMERA, T_camera_marker, MARKERS["north-a"][1])
    np.testing.assert_allclose(T, T_BUILDING_BASE, atol=1e-12)


def test_two_markers_fused_near_the_truth(sightings: list[MarkerSighting]) -> None:
    fix = fuse_building_pose(T_BASE_CAMERA, sightings)
    assert np.linalg.norm(fix.T_building_base[:3, 3] - T_BUILDING_BASE[:3, 3]) < 0.01  # 3 m away
    assert np.degrees(rotation_angle_rad(fix.T_building_base[:3, :3], T_BUILDING_BASE[:3, :3])) < 0.3
    assert fix.disagreement_m < 0.02 and len(fix.estimates) == 2
    # Fusing is better-determined than either marker alone.
    single = fuse_building_pose(T_BASE_CAMERA, sightings[:1])
    assert np.trace(fix.covariance[3:, 3:]) < np.trace(single.covariance[3:, 3:])
    assert single.disagreement_m == 0.0


def test_a_mis_surveyed_marker_shows_as_disagreement(sightings: list[MarkerSighting]) -> None:
    moved = MarkerSighting(
        sightings[1].name,
        make_T(t=(0.05, 0, 0)) @ sightings[1].T_building_marker,
        sightings[1].T_camera_marker,
        sightings[1].covariance,
    )
    fix = fuse_building_pose(T_BASE_CAMERA, [sightings[0], moved])
    assert fix.disagreement_m == pytest.approx(0.05, abs=0.01)
    offsets = sorted(e.offset_m for e in fix.estimates)
    assert offsets[1] < 0.05 and sum(offsets) == pytest.approx(fix.disagreement_m, abs=0.01)


def test_a_worse_marker_weighs_less(sightings: list[MarkerSighting]) -> None:
    doubtful = MarkerSighting(
        sightings[1].name,
        make_T(t=(0.05, 0, 0)) @ sightings[1].T_building_marker,
        sightings[1].T_camera_marker,
        sightings[1].covariance * 100.0,
        survey_sigma_m=0.02,
    )
    fix = fuse_building_pose(T_BASE_CAMERA, [sightings[0], doubtful])
    good = next(e for e in fix.estimates if e.name == sightings[0].name)
    assert good.offset_m < 0.01


def test_no_marker_in_view_is_an_error() -> None:
    with pytest.raises(InputError, match="no surveyed marker"):
        fuse_building_pose(T_BASE_CAMERA, [])
