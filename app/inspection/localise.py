"""Where a detected box is in the building: the second paper's eqs. 6 and 7, and its size in metres.

The paper (IV-B): "As the robot is facing the target object for inspection, in this application, the
distance D to the detected object is directly taken from a frontal ray of the lidar sensor, and the 2D
image points are converted to 3D points in camera frame" (eq. 6):

    x_cam = (b_x - c_x) * D / f,   y_cam = (b_y - c_y) * D / f,   z_cam = D

and then to the BIM frame "through successive homogeneous transformations" (eq. 7):

    X_building = T_building_map @ T_map_base @ T_base_lidar @ T_lidar_camera @ X_camera

(the paper's ``T^BIM_map T^map_robot T^robot_lidar T^lidar_cam``; ``base`` is the robot frame here). Two
things the paper leaves implicit are made exact: the box is undistorted first (the paper rectifies the
image; :func:`undistorted_box` finds the face's rectangle behind a box drawn round a distorted outline),
and D is the lidar's range, measured from the lidar, while eq. 6 needs the wall's depth along the camera's
axis: :func:`depth_from_frontal_range_m` moves the lidar's frontal return into the camera frame (on the
Scout the camera sits 0.25 m ahead of the base centre, the lidar ``mount_x_m``; taking D itself would put
every box that much behind the wall). The box's size follows from the same depth: ``width_m = w_px z / f_x``.
Once the BIM says which plane a box's face lies on, :func:`localise_on_plane` places it there exactly, the
face seen obliquely included (each edge at its own depth).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.core.problems import InputError
from app.geometry.transforms import inv, make_T
from app.robots.scout.drive import SCOUT_2
from app.robots.scout.lidar import PlanarLidar
from app.vision.camera import Camera

SCOUT_LIDAR_HEIGHT_M = SCOUT_2.height_m  # the ring sits on the Scout's top plate (its height does not enter D)


def T_base_lidar(lidar: PlanarLidar, height_m: float = SCOUT_LIDAR_HEIGHT_M) -> np.ndarray:
    """The lidar's frame in the base frame: ``mount_x_m`` ahead of the base centre, ``height_m`` up, ray 0
    along the base's x axis (the frame ``PlanarLidar`` casts its rays in)."""
    return make_T(None, (lidar.mount_x_m, 0.0, height_m))


def T_building_camera(
    T_building_map: np.ndarray, T_map_base: np.ndarray, T_base_lidar: np.ndarray, T_lidar_camera: np.ndarray
) -> np.ndarray:
    """Eq. 7's chain of transforms, from the camera's optical frame to the building (BIM) frame."""
    return T_building_map @ T_map_base @ T_base_lidar @ T_lidar_camera


def depth_from_frontal_range_m(range_m: float | Sequence[float], T_lidar_camera: np.ndarray) -> float:
    """The depth along the camera's axis of the lidar's frontal return at ``range_m``: the D of eq. 6 for a
    wall square to the camera, measured from the camera rather than the lidar. Several ranges (one per frame
    of the stabilisation window) give their median: one ring's +-2 cm noise would be most of the error."""
    ranges = np.atleast_1d(np.asarray(range_m, dtype=float))
    ranges = ranges[np.isfinite(ranges) & (ranges > 0)]
    if not len(ranges):
        raise InputError.at("Invalid range", "the lidar's frontal range must be a positive, finite number", "range_m")
    point_camera = inv(T_lidar_camera) @ np.array([float(np.median(ranges)), 0.0, 0.0, 1.0])
    return float(point_camera[2])


@dataclass(frozen=True)
class FrontalFan:
    """The lidar's rays ahead at one goal, for the range toward each detected object: each ray's direction
    (radians in the lidar's frame, 0 ahead, counter-clockwise), its median range over the window's frames
    (metres, ``inf``: no return) and the lidar's pose in the building frame (eq. 7's chain)."""

    angles_rad: np.ndarray
    ranges_m: np.ndarray
    T_building_lidar: np.ndarray

    @classmethod
    def of(cls, angles_rad: Sequence[float], frames_m: Sequence[Sequence[float]], T_building_lidar: np.ndarray):
        """The fan from one reading per frame (frames x rays): each ray's median over the frames."""
        readings = np.asarray(frames_m, dtype=float).reshape(-1, len(angles_rad))
        finite = np.where(np.isfinite(readings), readings, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a ray without any return: all NaN
            ranges = np.nan_to_num(np.nanmedian(finite, axis=0), nan=np.inf)
        return cls(np.asarray(angles_rad, dtype=float), ranges, np.asarray(T_building_lidar, dtype=float))

    def return_toward(self, direction_building: Sequence[float]) -> np.ndarray | None:
        """Where the ray nearest the horizontal bearing of ``direction_building`` (a direction in the building
        frame) hit (building frame, metres); None when that ray has no return or the bearing is outside the
        fan."""
        d = self.T_building_lidar[:3, :3].T @ np.asarray(direction_building, dtype=float)
        bearing = float(np.arctan2(d[1], d[0]))
        off = np.abs(np.angle(np.exp(1j * (self.angles_rad - bearing))))
        ray = int(np.argmin(off))
        spacing = float(np.median(np.abs(np.diff(self.angles_rad)))) if len(self.angles_rad) > 1 else np.inf
        if off[ray] > spacing or not np.isfinite(self.ranges_m[ray]):
            return None
        a, r = self.angles_rad[ray], float(self.ranges_m[ray])
        return (self.T_building_lidar @ np.array([r * np.cos(a), r * np.sin(a), 0.0, 1.0]))[:3]


@dataclass(frozen=True)
class LocalisedBox:
    """A detected box placed in the building: its centre (building frame, metres), its size on the wall,
    the horizontal direction back toward the camera (the wall's normal as the view sees it), and where it
    came from (class, confidence, pixel box, frame)."""

    class_name: str
    confidence: float
    box_px: tuple[float, float, float, float]
    centre_building_m: np.ndarray  # (3,)
    width_m: float
    height_m: float
    normal_building: np.ndarray  # (3,), unit, z = 0
    depth_m: float
    frame_seq: int | None = None


def camera_point_m(centre_px: Sequence[float], depth_m: float, camera: Camera) -> np.ndarray:
    """Eq. 6: the point in the camera frame (metres) seen at pixel ``centre_px`` at depth ``depth_m``, the
    pixel undistorted first (``(b - c) / f`` is the normalized image point of an ideal camera)."""
    xy = camera.undistort_normalized(np.asarray(centre_px, dtype=float).reshape(1, 2))[0]
    return np.array([xy[0] * depth_m, xy[1] * depth_m, depth_m])


def undistorted_box(box_px: Sequence[float], camera: Camera) -> np.ndarray:
    """The normalized image rectangle ``(x1, y1, x2, y2)`` of a face square to the camera whose distorted
    image has the pixel box ``box_px``. Distortion bends the face's straight edges, and the box touches each
    bent edge where it reaches farthest out: at the point of the box's side nearest the principal point
    under barrel distortion, at its corners under pincushion. Of those three points per side, the one
    undistorting farthest in lies on the straight edge."""
    x1, y1, x2, y2 = (float(v) for v in box_px)
    um, vm = float(np.clip(camera.cx, x1, x2)), float(np.clip(camera.cy, y1, y2))
    sides = np.array(
        [
            [(x1, vm), (x1, y1), (x1, y2)],
            [(um, y1), (x1, y1), (x2, y1)],
            [(x2, vm), (x2, y1), (x2, y2)],
            [(um, y2), (x1, y2), (x2, y2)],
        ]
    )
    xy = camera.undistort_normalized(sides.reshape(-1, 2)).reshape(4, 3, 2)
    return np.array([xy[0, :, 0].max(), xy[1, :, 1].max(), xy[2, :, 0].min(), xy[3, :, 1].min()])


def localise(
    class_name: str,
    confidence: float,
    box_px: Sequence[float],
    depth_m: float,
    camera: Camera,
    T_building_camera: np.ndarray,
    frame_seq: int | None = None,
) -> LocalisedBox:
    """The box ``box_px`` (x1, y1, x2, y2) of a detection, its wall at ``depth_m`` along the camera's axis,
    placed in the building frame by eqs. 6 and 7 (``T_building_camera`` is eq. 7's chain)."""
    x1, y1, x2, y2 = _checked_box(box_px)
    if not np.isfinite(depth_m) or depth_m <= 0:
        raise InputError.at("Invalid depth", "must be a positive, finite number (metres)", "depth_m")
    rectangle = undistorted_box((x1, y1, x2, y2), camera) * depth_m
    centre_camera = np.array([(rectangle[0] + rectangle[2]) / 2.0, (rectangle[1] + rectangle[3]) / 2.0, depth_m])
    centre = (T_building_camera @ np.append(centre_camera, 1.0))[:3]
    toward_camera = -T_building_camera[:3, 2].copy()
    toward_camera[2] = 0.0
    norm = float(np.linalg.norm(toward_camera))
    if norm < 1e-9:
        raise InputError.at("Invalid camera pose", "the camera looks straight up or down", "T_building_camera")
    width_m, height_m = float(rectangle[2] - rectangle[0]), float(rectangle[3] - rectangle[1])
    return LocalisedBox(
        class_name,
        float(confidence),
        (x1, y1, x2, y2),
        centre,
        width_m,
        height_m,
        toward_camera / norm,
        float(depth_m),
        frame_seq,
    )


def localise_on_plane(
    class_name: str,
    confidence: float,
    box_px: Sequence[float],
    point_m: Sequence[float],
    normal: Sequence[float],
    camera: Camera,
    T_building_camera: np.ndarray,
    frame_seq: int | None = None,
) -> LocalisedBox:
    """The box ``box_px`` of an upright rectangle on the vertical plane through ``point_m`` with horizontal
    ``normal`` (building frame), seen by a level camera: eq. 6 with the depth of each part of the face
    rather than one depth for all, exact for a face seen obliquely. A level camera images the face's
    vertical edges as the box's sides, so each side's ray meets the plane at that edge; the box's top and
    bottom are the face's top and bottom edges where they reach farthest from the image's centre row: at
    the nearer edge for a part of the face beyond the camera's height on that side, else at the farther
    one. ``normal`` may point either way; the box's ``normal_building`` points toward the camera."""
    x1, y1, x2, y2 = undistorted_box(_checked_box(box_px), camera)
    R, eye = T_building_camera[:3, :3], T_building_camera[:3, 3]
    n_camera = R.T @ np.asarray(normal, dtype=float)
    offset = float(n_camera @ (R.T @ (np.asarray(point_m, dtype=float) - eye)))
    y_mid = (y1 + y2) / 2.0
    with np.errstate(divide="ignore"):
        depths = offset / (n_camera[0] * np.array([x1, x2]) + n_camera[1] * y_mid + n_camera[2])
    if not (np.isfinite(depths).all() and (depths > 0).all()):
        raise InputError.at("Invalid plane", "the box's sides do not meet the plane in front of the camera", "point_m")
    z_left, z_right = (float(z) for z in depths)
    near, far = min(z_left, z_right), max(z_left, z_right)
    top = y1 * (near if y1 < 0 else far)
    bottom = y2 * (near if y2 > 0 else far)
    left, right = np.array([x1 * z_left, z_left]), np.array([x2 * z_right, z_right])
    centre_camera = np.array([(left[0] + right[0]) / 2.0, (top + bottom) / 2.0, (z_left + z_right) / 2.0])
    centre = (T_building_camera @ np.append(centre_camera, 1.0))[:3]
    toward_camera = np.asarray(normal, dtype=float) * (1.0 if offset < 0 else -1.0)
    return LocalisedBox(
        class_name,
        float(confidence),
        tuple(float(v) for v in box_px),  # type: ignore[arg-type]
        centre,
        float(np.linalg.norm(right - left)),
        float(bottom - top),
        toward_camera / np.linalg.norm(toward_camera),
        float(centre_camera[2]),
        frame_seq,
    )


def _checked_box(box_px: Sequence[float]) -> tuple[float, float, float, float]:
    x1, y1, x2, y2 = (float(v) for v in box_px)
    if not (x2 > x1 and y2 > y1):
        raise InputError.at("Invalid box", "must be x1, y1, x2, y2 with x2 > x1 and y2 > y1", "box_px")
    return x1, y1, x2, y2
