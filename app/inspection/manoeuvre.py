"""The fine manoeuvre: a closer, centred view of what the detector saw at a goal point (the second paper, eqs. 8-12).

The paper (IV-C): "Two values namely, yaw and move distance, (Y M) are calculated from the current
detections and the camera's intrinsic parameters for fine-grain rotation and linear adjustment":

- eq. 8, yaw: ``dtheta_i = atan((c_x - b_x_i) / f)``; positive turns the robot counter-clockwise seen from
  above (to its left, the base frame's positive yaw), which brings a box left of the image centre to it;
- eq. 9, move distance: ``Md_i = D (1 - b_h_i / p_h_i)``, ``b_h_i`` the box's height and ``p_h_i`` its class's
  anchor box height, both in pixels: "by achieving a viewpoint with object dimensions in an image frame
  resembling that of anchor box dimensions will ensure high confidence detections"; positive is forward;
- eq. 10, the cap that keeps every object in view, the camera being unable to pitch:
  ``Md_max = D (1 - beta / (I_h / 2))`` with ``beta = max_i(|b_y_i - c_y| + b_h_i / 2)``; ``I_h / 2`` is
  taken from the principal point to the nearer of the image's top and bottom edges;
- several objects: "the arithmetic mean of yaw values and maximum value of move distances", capped by eq. 10;
- eqs. 11-12: the move as a displacement ``(Md cos dtheta, Md sin dtheta)`` (forward, left) in the
  camera's horizontal frame, turned by the robot's heading into a fine goal in the building frame.

A goal may tilt the PTZ camera (a high window, ``app.bim.goals``); the manoeuvre keeps that tilt and
makes the equations exact for it (at tilt 0 they are the paper's): eq. 8 takes the horizontal bearing of the
box centre's ray, ``atan(x / (cos t - y sin t))`` with ``(x, y)`` its normalized image point and ``t`` the
tilt (positive: down); D becomes the wall's horizontal distance ahead of the camera (``depth_m cos t``, the
camera's axis meeting the wall at ``depth_m``), eq. 9 moves by it; and eq. 10 keeps each box's top and
bottom rows inside the image's height as the camera comes closer: a row at angle ``b`` below the horizontal
(``atan((v - c_y) / f_y) + t``), on the wall ``Y = D tan b`` below the camera, stays in view while
``atan(Y / (D - Md)) - t`` is within the half field of view, which at ``t = 0`` is eq. 10.

Unlike the paper, which rotates about the robot's centre and turns it back to face the wall (``psi_F =
alpha - 180``), the fine goal here keeps the yaw of eq. 8 and moves the camera (0.25 m ahead of the base
centre on the Scout) rather than the base centre, so the objects end up centred. :func:`manoeuvre_done` is
the paper's stop: under 2 degrees and 5 cm.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from app.core.problems import InputError
from app.inspection.stabilise import StableBox
from app.robots.scout.drive import Pose2D, wrap_angle_rad
from app.vision.camera import Camera

YAW_TOLERANCE_DEG = 2.0  # the paper's thresholds for a fine manoeuvre to be done
MOVE_TOLERANCE_M = 0.05


def yaw_rad(centre_u_px: float, camera: Camera, centre_v_px: float | None = None, tilt_rad: float = 0.0) -> float:
    """Eq. 8: the yaw that brings a box centred at column ``centre_u_px`` (row ``centre_v_px``) to the image
    centre, the camera tilted by ``tilt_rad`` (positive: down; 0: the paper's level camera)."""
    x = (centre_u_px - camera.cx) / camera.fx
    y = 0.0 if centre_v_px is None else (centre_v_px - camera.cy) / camera.fy
    return math.atan(-x / (math.cos(tilt_rad) - y * math.sin(tilt_rad)))


def tilt_of(T_base_camera: np.ndarray) -> float:
    """The camera's tilt below the horizontal (radians, positive: down) from its optical axis in the base frame."""
    axis = T_base_camera[:3, 2]
    return math.atan2(-float(axis[2]), math.hypot(float(axis[0]), float(axis[1])))


def move_m(height_px: float, anchor_height_px: float, depth_m: float) -> float:
    """Eq. 9: how far to move toward (positive) or away from the object so it appears ``anchor_height_px``
    tall, from ``depth_m`` away."""
    return depth_m * (1.0 - height_px / anchor_height_px)


def max_move_m(boxes: Sequence[StableBox], camera: Camera, depth_m: float, tilt_rad: float = 0.0) -> float:
    """Eq. 10: the farthest forward move that keeps every box inside the image's height, the wall
    ``depth_m`` ahead horizontally and the camera tilted by ``tilt_rad`` (positive: down). Level, each row
    ``v`` caps it at ``D (1 - |v - c_y| / (I_h / 2))``: the paper's ``D (1 - beta / (I_h / 2))`` for the row
    farthest from the centre."""
    half_height_px = min(camera.cy + 0.5, camera.height - 0.5 - camera.cy)
    phi = math.atan(half_height_px / camera.fy)
    cap = math.inf
    for row in (v for b in boxes for v in (b.box_px[1], b.box_px[3])):
        below = math.atan((row - camera.cy) / camera.fy) + tilt_rad  # the row's angle below the horizontal
        limit = tilt_rad + phi if below > 0 else phi - tilt_rad  # how far from the horizontal it may go
        if below != 0.0 and limit < math.pi / 2:
            cap = min(cap, depth_m - depth_m * abs(math.tan(below)) / math.tan(limit))
    return cap


@dataclass(frozen=True)
class FineManoeuvre:
    """One fine manoeuvre: the yaw (radians, counter-clockwise) and move (metres, forward) in the camera's
    horizontal frame, whether eq. 10 capped the move, and the fine goal pose of the base (building frame)."""

    yaw_rad: float
    move_m: float
    capped: bool
    goal: Pose2D


def fine_manoeuvre(
    boxes: Sequence[StableBox],
    camera: Camera,
    depth_m: float,
    anchor_height_px: Mapping[str, float],
    pose: Pose2D,
    T_base_camera: np.ndarray,
) -> FineManoeuvre:
    """Eqs. 8-12 for the ``boxes`` seen from ``pose`` (the base in the building frame), their wall at
    ``depth_m`` along the camera's axis: mean yaw, the largest move capped by eq. 10, and the fine goal.
    ``anchor_height_px``: per class, the box height the detector is most confident at. The camera's tilt
    comes from ``T_base_camera``; tilted, ``depth_m`` is where its axis meets the wall."""
    if not boxes:
        raise InputError.at("Invalid fine manoeuvre", "needs at least one detection", "boxes")
    missing = sorted({b.class_name for b in boxes} - set(anchor_height_px))
    if missing:
        raise InputError.at("Invalid fine manoeuvre", f"no anchor height for {', '.join(missing)}", "anchor_height_px")
    tilt = tilt_of(T_base_camera)
    ahead_m = depth_m * math.cos(tilt)  # the wall's horizontal distance ahead of the camera
    yaw = float(np.mean([yaw_rad(b.centre_px[0], camera, b.centre_px[1], tilt) for b in boxes]))
    move = max(move_m(b.box_px[3] - b.box_px[1], anchor_height_px[b.class_name], ahead_m) for b in boxes)
    cap = max_move_m(boxes, camera, ahead_m, tilt)
    capped = move > cap
    move = min(move, cap)
    return FineManoeuvre(yaw, move, capped, fine_goal(pose, yaw, move, T_base_camera))


def fine_goal(pose: Pose2D, yaw: float, move: float, T_base_camera: np.ndarray) -> Pose2D:
    """Eqs. 11-12: the base's pose after the camera turns by ``yaw`` and moves ``move`` along its new axis.

    The camera's horizontal heading is the base's plus its pan (from ``T_base_camera``'s optical axis); eq. 11
    gives the displacement ``(move cos yaw, move sin yaw)`` in the camera's horizontal frame, eq. 12 turns it
    by that heading into the building frame; the base follows the camera, keeping its mount offset."""
    axis = T_base_camera[:3, 2]
    pan = math.atan2(axis[1], axis[0])
    mount_xy = T_base_camera[:2, 3]

    def rotate(angle: float, v: np.ndarray) -> np.ndarray:
        c, s = math.cos(angle), math.sin(angle)
        return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])

    camera_xy = np.array([pose.x_m, pose.y_m]) + rotate(pose.yaw_rad, mount_xy)
    heading = pose.yaw_rad + pan
    camera_xy = camera_xy + rotate(heading, np.array([move * math.cos(yaw), move * math.sin(yaw)]))
    base_yaw = wrap_angle_rad(pose.yaw_rad + yaw)
    base_xy = camera_xy - rotate(base_yaw, mount_xy)
    return Pose2D(float(base_xy[0]), float(base_xy[1]), base_yaw)


def manoeuvre_done(
    manoeuvre: FineManoeuvre, yaw_tolerance_deg: float = YAW_TOLERANCE_DEG, move_tolerance_m: float = MOVE_TOLERANCE_M
) -> bool:
    """The paper's stop: the yaw under 2 degrees and the move under 5 cm (V-B.3); then detect again."""
    return abs(math.degrees(manoeuvre.yaw_rad)) < yaw_tolerance_deg and abs(manoeuvre.move_m) < move_tolerance_m
