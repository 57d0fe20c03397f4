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

The PTZ camera may be tilted at a goal (a high window: ``app.bim.goals``), and its tilt is in eq. 7's
``T_lidar_camera``. The lidar stays planar and level, so its range is no longer a depth along the camera's
axis: the frontal return gives the wall as a vertical plane (square to the camera's horizontal heading, as a
goal faces its wall), D is the distance along the camera's axis to that plane, and each pixel's ray is
intersected with it. For a level camera this is eq. 6 exactly; :func:`localise_on_plane` solves a tilted
view's rectangle on the BIM's plane from the box (the face's vertical edges converge in the image).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from app.core.problems import InputError
from app.geometry.transforms import make_T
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
    """The distance along the camera's axis to the wall through the lidar's frontal return at ``range_m``, the
    wall a vertical plane square to the camera's horizontal heading: the D of eq. 6, measured from the camera
    rather than the lidar (a level camera: the return's depth along its axis; tilted: its axis meets the wall
    farther, at the horizontal distance over the cosine of the tilt). Several ranges (one per frame of the
    stabilisation window) give their median: one ring's +-2 cm noise would be most of the error."""
    ranges = np.atleast_1d(np.asarray(range_m, dtype=float))
    ranges = ranges[np.isfinite(ranges) & (ranges > 0)]
    if not len(ranges):
        raise InputError.at("Invalid range", "the lidar's frontal range must be a positive, finite number", "range_m")
    return depth_along_axis_m(np.array([float(np.median(ranges)), 0.0, 0.0]), T_lidar_camera)


def horizontal_heading(T_a_camera: np.ndarray) -> np.ndarray:
    """The camera's horizontal heading (unit, z = 0) in frame ``a`` (z up: the building, the base, the lidar)."""
    heading = np.array([T_a_camera[0, 2], T_a_camera[1, 2], 0.0])
    norm = float(np.linalg.norm(heading))
    if norm < 1e-9:
        raise InputError.at("Invalid camera pose", "the camera looks straight up or down", "T_building_camera")
    return heading / norm


def depth_along_axis_m(point_a: Sequence[float], T_a_camera: np.ndarray) -> float:
    """The distance along the camera's axis to the vertical plane through ``point_a`` (frame ``a``, z up)
    square to the camera's horizontal heading: how far ahead eq. 6 puts the wall that point lies on."""
    heading = horizontal_heading(T_a_camera)
    ahead_m = float((np.asarray(point_a, dtype=float) - T_a_camera[:3, 3]) @ heading)
    return ahead_m / float(T_a_camera[:3, 2] @ heading)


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

    def ray_toward(self, direction_building: Sequence[float]) -> tuple[np.ndarray, float] | None:
        """The ray nearest the horizontal bearing of ``direction_building`` (a direction in the building
        frame): its direction (building frame, unit) and range (``inf``: no return); None when the bearing is
        outside the fan."""
        d = self.T_building_lidar[:3, :3].T @ np.asarray(direction_building, dtype=float)
        bearing = float(np.arctan2(d[1], d[0]))
        off = np.abs(np.angle(np.exp(1j * (self.angles_rad - bearing))))
        ray = int(np.argmin(off))
        spacing = float(np.median(np.abs(np.diff(self.angles_rad)))) if len(self.angles_rad) > 1 else np.inf
        if off[ray] > spacing:
            return None
        a = self.angles_rad[ray]
        return self.T_building_lidar[:3, :3] @ np.array([np.cos(a), np.sin(a), 0.0]), float(self.ranges_m[ray])

    def return_toward(self, direction_building: Sequence[float]) -> np.ndarray | None:
        """Where the ray nearest the horizontal bearing of ``direction_building`` (a direction in the building
        frame) hit (building frame, metres); None when that ray has no return or the bearing is outside the
        fan."""
        ray = self.ray_toward(direction_building)
        if ray is None or not np.isfinite(ray[1]):
            return None
        return self.T_building_lidar[:3, 3] + ray[1] * ray[0]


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
    """The box ``box_px`` (x1, y1, x2, y2) of a detection placed in the building frame by eqs. 6 and 7
    (``T_building_camera`` is eq. 7's chain), its wall the vertical plane square to the camera's horizontal
    heading that the camera's axis meets at ``depth_m`` (:func:`depth_from_frontal_range_m`). A level
    camera's plane is ``z = depth_m`` in the camera frame: eq. 6 as the paper writes it; a tilted camera's
    rectangle on that plane is solved from the box (:func:`_tilted_on_plane`)."""
    x1, y1, x2, y2 = _checked_box(box_px)
    if not np.isfinite(depth_m) or depth_m <= 0:
        raise InputError.at("Invalid depth", "must be a positive, finite number (metres)", "depth_m")
    heading = horizontal_heading(T_building_camera)
    on_axis = T_building_camera[:3, 3] + depth_m * T_building_camera[:3, 2]
    if abs(float(T_building_camera[2, 2])) > 1e-6:
        placed = _tilted_on_plane(
            class_name, confidence, box_px, on_axis, heading, camera, T_building_camera, frame_seq
        )
        return replace(placed, depth_m=float(depth_m))
    centre, width_m, height_m = _rays_on_plane((x1, y1, x2, y2), on_axis, heading, camera, T_building_camera)
    return LocalisedBox(
        class_name,
        float(confidence),
        (x1, y1, x2, y2),
        centre,
        width_m,
        height_m,
        -heading,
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
    one. ``normal`` may point either way; the box's ``normal_building`` points toward the camera.

    A tilted camera (its axis off the horizontal) images the face's vertical edges converging, so the box's
    sides are no edge's image: :func:`_tilted_on_plane` solves for the rectangle whose image's box is
    ``box_px``."""
    if abs(float(T_building_camera[2, 2])) > 1e-6:
        return _tilted_on_plane(class_name, confidence, box_px, point_m, normal, camera, T_building_camera, frame_seq)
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


def _rays_on_plane(
    box_px: Sequence[float], point_m: np.ndarray, normal: np.ndarray, camera: Camera, T_building_camera: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """The box's centre (building frame) and its width and height (metres) where the rays of its centre and
    of the middles of its sides (undistorted: :func:`undistorted_box`) meet the plane through ``point_m``
    with ``normal``: eq. 6 for a plane square to the camera's axis."""
    R, eye = T_building_camera[:3, :3], T_building_camera[:3, 3]
    n_camera = R.T @ np.asarray(normal, dtype=float)
    offset = float(n_camera @ (R.T @ (np.asarray(point_m, dtype=float) - eye)))
    left, top, right, bottom = undistorted_box(box_px, camera)
    xm, ym = (left + right) / 2.0, (top + bottom) / 2.0
    rays = np.array([[xm, ym, 1.0], [left, ym, 1.0], [right, ym, 1.0], [xm, top, 1.0], [xm, bottom, 1.0]])
    with np.errstate(divide="ignore"):
        scale = offset / (rays @ n_camera)
    if not (np.isfinite(scale).all() and (scale > 0).all()):
        raise InputError.at("Invalid box", "its rays do not meet the wall ahead of the camera", "box_px")
    points = rays * scale[:, None]  # each ray where it meets the plane
    centre = (T_building_camera @ np.append(points[0], 1.0))[:3]
    return centre, float(np.linalg.norm(points[2] - points[1])), float(np.linalg.norm(points[4] - points[3]))


OUTLINE_SAMPLES = 9  # points per edge of a face's outline: lens distortion bends its straight edges


def _tilted_on_plane(
    class_name: str,
    confidence: float,
    box_px: Sequence[float],
    point_m: Sequence[float],
    normal: Sequence[float],
    camera: Camera,
    T_building_camera: np.ndarray,
    frame_seq: int | None,
) -> LocalisedBox:
    """:func:`localise_on_plane` for a tilted camera: the upright rectangle (centre along the plane and in
    height, width, height) on the plane whose outline, projected with the camera's distortion, has the
    pixel box ``box_px``; four equations in four unknowns, solved by least squares from the rectangle where
    the rays of the box's centre and sides meet the plane (:func:`_rays_on_plane`)."""
    box = np.array(_checked_box(box_px))
    eye = T_building_camera[:3, 3]
    normal = np.asarray(normal, dtype=float)
    normal = normal / np.linalg.norm(normal)
    point = np.asarray(point_m, dtype=float)
    toward_camera = normal if float((eye - point) @ normal) > 0 else -normal
    right = np.array([-toward_camera[1], toward_camera[0], 0.0])  # seen from the camera, to its right
    start, first_width_m, first_height_m = _rays_on_plane(box, point, normal, camera, T_building_camera)
    steps = np.linspace(-0.5, 0.5, OUTLINE_SAMPLES)
    edge = np.concatenate([np.column_stack([steps, np.full_like(steps, v)]) for v in (-0.5, 0.5)])
    outline = np.concatenate([edge, edge[:, ::-1]])  # (r, z) in units of the width and height
    T_camera_building = np.linalg.inv(T_building_camera)

    def box_of(unknowns: np.ndarray) -> np.ndarray:
        r, z, width, height = unknowns
        points = start + (r + outline[:, :1] * width) * right + (z + outline[:, 1:] * height) * np.array([0, 0, 1.0])
        uv = camera.project(points @ T_camera_building[:3, :3].T + T_camera_building[:3, 3])
        return np.concatenate([uv.min(axis=0), uv.max(axis=0)]) - box

    solved = least_squares(box_of, np.array([0.0, 0.0, first_width_m, first_height_m]), method="lm", xtol=1e-12)
    r, z, width, height = solved.x
    if not (np.isfinite(solved.x).all() and width > 0 and height > 0):
        raise InputError.at("Invalid plane", "no rectangle on the plane images as the box", "point_m")
    centre = start + r * right + z * np.array([0.0, 0.0, 1.0])
    return LocalisedBox(
        class_name,
        float(confidence),
        tuple(float(v) for v in box_px),  # type: ignore[arg-type]
        centre,
        float(width),
        float(height),
        toward_camera,
        depth_along_axis_m(point, T_building_camera),
        frame_seq,
    )


def _checked_box(box_px: Sequence[float]) -> tuple[float, float, float, float]:
    x1, y1, x2, y2 = (float(v) for v in box_px)
    if not (x2 > x1 and y2 > y1):
        raise InputError.at("Invalid box", "must be x1, y1, x2, y2 with x2 > x1 and y2 > y1", "box_px")
    return x1, y1, x2, y2
