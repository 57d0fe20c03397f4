"""A simulated wall for the inspection tests: a storey whose one wall stands at x = WALL_X_M, the Scout in
front of it with its real mounts (PTZ camera, lidar ring), components on the wall, and what the robot
measures of them: each face's pixel box (its outline projected through the camera's distortion) and the
lidar's frontal range D, ray-cast against the grid."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from app.bim.building import Component, component_kind
from app.bim.visibility import face_of, pixels_of
from app.detection.detector import Box
from app.geometry.transforms import inv
from app.inspection.localise import T_base_lidar
from app.inspection.mission import FrameWindow
from app.inspection.stabilise import DetectedFrame
from app.navigation.grid import OccupancyGrid
from app.robots.scout.drive import Pose2D, T_from_pose
from app.robots.scout.lidar import PlanarLidar, RayCaster
from app.robots.scout.ptz import PtzMount
from app.vision.camera import Camera

WALL_X_M = 5.0
CAMERA = Camera.from_json((Path(__file__).resolve().parents[2] / "examples" / "camera.json").read_text())
IDEAL = Camera.from_intrinsics(1000.0, 1000.0, 640.0, 480.0, 1280, 960)  # no distortion, centred
LIDAR = PlanarLidar(mount_x_m=0.1)
PTZ = PtzMount()
_GRID = np.zeros((200, 200), bool)
_GRID[:, int(WALL_X_M / 0.05) :] = True  # cells from x = 5 m on: the wall (grid origin at (0, -5))
GRID = OccupancyGrid(_GRID, 0.05, (0.0, -5.0))
CASTER = RayCaster(GRID)


def on_wall(
    guid: str, y_m: float, bottom_m: float, width_m: float, height_m: float, ifc_class: str = "IfcSwitchingDevice"
) -> Component:
    """A component mounted on the wall's face (facing -x), 1 cm deep."""
    depth_m = 0.01
    position = np.array([WALL_X_M - depth_m / 2, y_m, bottom_m])
    return Component(guid, ifc_class, guid, "Level 1", position, width_m, height_m, depth_m, np.array([-1.0, 0.0, 0.0]))


def T_building_camera(pose: Pose2D, tilt_rad: float = 0.0) -> np.ndarray:
    """The PTZ camera's optical frame with the Scout at ``pose``, tilted by ``tilt_rad`` (positive: down)."""
    return T_from_pose(pose) @ PTZ.T_base_camera(0.0, tilt_rad)


def box_px(
    component: Component,
    pose: Pose2D,
    rng: np.random.Generator | None = None,
    noise_px: float = 0.0,
    tilt_rad: float = 0.0,
) -> tuple[float, ...]:
    """The component's face as the camera (tilted by ``tilt_rad``) images it (its outline, distortion
    included), with per-coordinate Gaussian noise of ``noise_px``."""
    face = face_of(component, samples_per_side=1)
    t = np.linspace(0.0, 1.0, 33)[:, None]
    c = face.corners
    outline = np.vstack([c[k] + t * (c[(k + 1) % 4] - c[k]) for k in range(4)])
    uv = pixels_of(outline, T_building_camera(pose, tilt_rad), CAMERA)[0]
    box = np.concatenate([uv.min(axis=0), uv.max(axis=0)])
    if rng is not None:
        box = box + rng.normal(0.0, noise_px, 4)
    return tuple(float(v) for v in box)


def frontal_range_m(pose: Pose2D, rng: np.random.Generator | None = None) -> float:
    """The lidar's ray 0 from ``pose``, with the RS-LiDAR-16's range noise when ``rng`` is given."""
    return float(LIDAR.scan(CASTER, pose, rng)[0])


class WallInspectionSite:
    """The wall as an :class:`~app.inspection.mission.InspectionSite`: the Scout is set where it is driven; a
    window of frames gives ``item``'s outline as a box of its kind with 1.5 px noise per edge and the lidar's
    noisy range, and ``task_boxes(pose)`` (when given) per other task the boxes its model would see."""

    def __init__(self, item: Component, rng: np.random.Generator, task_boxes=None) -> None:
        self.item, self.rng, self.task_boxes = item, rng, task_boxes
        self.pose: Pose2D | None = None
        self.tilt_rad = 0.0

    def point_camera(self, tilt_rad: float) -> None:
        self.tilt_rad = tilt_rad

    def drive_to(self, pose) -> str | None:
        self.pose = Pose2D(*pose)
        return None

    def take_window(self, count: int, look_at: Sequence[Component] = ()) -> FrameWindow:
        kind = component_kind(self.item.ifc_class)
        boxes = [box_px(self.item, self.pose, self.rng, 1.5, self.tilt_rad) for _ in range(count)]
        frames = [DetectedFrame(k, [Box(kind, 0.9, b)]) for k, b in enumerate(boxes)]
        ranges = [frontal_range_m(self.pose, self.rng) for _ in range(count)]
        T_base_camera = PTZ.T_base_camera(0.0, self.tilt_rad)
        T_lidar_camera = inv(T_base_lidar(LIDAR)) @ T_base_camera
        tasks = {}
        for task, task_box in (self.task_boxes(self.pose) if self.task_boxes else {}).items():
            tasks[task] = [DetectedFrame(k, task_box) for k in range(count)]
        now = datetime(2026, 12, 17, 9, tzinfo=UTC)
        T = T_building_camera(self.pose, self.tilt_rad)
        return FrameWindow(frames, ranges, CAMERA, T, T_lidar_camera, self.pose, T_base_camera, CAMERA, b"", now,
                           task_frames=tasks)  # fmt: skip
