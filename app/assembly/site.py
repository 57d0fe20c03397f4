"""The assembly site the plan check and the simulator share: robot base, building marker, base camera, staging.

A site (:class:`SiteGeometry`) is what the arm can hit and what the base camera must see, in the building
frame: the robot base at ``T_building_base``; the building marker's board lying on the floor (the first
paper's four 276 mm tags, 2 x 2 at 380 mm, on a board 30 mm wider); the base camera rigidly fixed on the
robot's base on a boom (a mast behind the robot and a beam out to the camera, which looks straight down on
the work area). :data:`DEFAULT_SITE` is the simulated site (``sim.scene``), and the one ``insitu plan
check`` assumes when it is given no other.

A staged block is usable when the base camera sees both of its 56 mm tags whole, at least
:data:`MIN_TAG_PX` pixels across, and it lies clear of the wall and of the marker board (the fingers need
:data:`FINGER_ROOM_M` beside it). :func:`default_staging` puts the blocks of a design that gives no staging
area on a grid of such places within the arm's reach, nearest the grid's origin first, or refuses the
design with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from app.assembly.design import TITLE, BlockSize
from app.core.problems import InputError
from app.geometry.obb import OrientedBoxes, overlap_depth_m
from app.geometry.transforms import T_from_xyzabc, apply, inv, make_T
from app.robots.arm.axis_step import WRIST_SINGULAR_DEG
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER, ArmModel, GripperModel
from app.vision.bundles import BLOCK_TAG_SIZE_M
from app.vision.camera import Camera

MIN_TAG_PX = 16.0  # a staged block's tag side in the image: smaller ones are not reliably detected
IMAGE_MARGIN_PX = 8.0  # tag corners at least this far inside the image
FINGER_ROOM_M = 0.02  # free floor beside a staged block's long sides, for the open fingers
WALL_ROOM_M = 0.05  # free floor between a staged block and the wall or the marker board
JOINT_MARGIN_DEG = 3.0  # an axis nearer its limit than this leaves the controller no room for corrections
WRIST_MARGIN_DEG = WRIST_SINGULAR_DEG  # default staging: no pick with A5 nearer 0 than this (the controller's)
STAGING_REACH_M = (1.0, 1.9)  # default staging: from the A1 axis, where the arm moves freely (gripper down)
ROBOT_FOOT_HALF_M = 0.35  # half the side of the floor the robot's base stands on, about the A1 axis
TAG_OFFSET_M = 0.0425  # a block's two tags sit this far either side of its centre, along its length
GRID_ORIGIN_M = (0.6, -1.0)  # the default staging grid: rows along -y from here, further rows along +x
GRID_PITCH_M = (0.21, 0.11)  # between rows (x), between blocks in a row (y): 40 and 40 mm free floor
MARKER_BOARD_HALF_M = 0.19 + 0.138 + 0.03  # half the board's side: half the pitch, half a tag, the margin


def look_at(position_m: np.ndarray, target_m: np.ndarray, image_up_m: np.ndarray) -> np.ndarray:
    """``T_frame_camera`` of an optical camera at ``position_m`` looking at ``target_m``, with the image's
    up direction as close to ``image_up_m`` as the view allows (all in one frame)."""
    z = np.asarray(target_m, float) - np.asarray(position_m, float)
    z /= np.linalg.norm(z)
    x = np.cross(-np.asarray(image_up_m, float), z)  # image y points down: x = y cross z with y = -up
    x /= np.linalg.norm(x)
    return make_T(np.column_stack((x, np.cross(z, x), z)), position_m)


def _box_between(a_m: np.ndarray, b_m: np.ndarray, half_width_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, rotation, half extents) of a square-section box from ``a_m`` to ``b_m``."""
    x = (b_m - a_m) / np.linalg.norm(b_m - a_m)
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    R = np.column_stack((x, y, np.cross(x, y)))
    return (a_m + b_m) / 2, R, np.array([np.linalg.norm(b_m - a_m) / 2, half_width_m, half_width_m])


@dataclass(frozen=True)
class SiteGeometry:
    """Where the robot, the building marker and the base camera stand (building frame, metres)."""

    T_building_base: np.ndarray
    T_building_marker: np.ndarray  # the marker bundle's frame: board centre, z down into the floor
    camera: Camera
    T_base_camera: np.ndarray
    mast_foot_base_m: tuple[float, float] = (-0.7, 0.0)  # the boom's mast, behind the robot (base frame)
    boom_height_m: float = 2.45

    @property
    def T_building_camera(self) -> np.ndarray:
        return self.T_building_base @ self.T_base_camera

    def obstacles(self) -> tuple[list[str], OrientedBoxes]:
        """What the arm and a carried block must not reach into besides the wall: the marker board (2 mm
        on the floor), the boom's mast and beam and the camera housing; names and boxes, building frame."""
        board = (self.T_building_marker[:3, 3] + [0.0, 0.0, 0.001], self.T_building_marker[:3, :3])
        foot = apply(self.T_building_base, np.array([*self.mast_foot_base_m, 0.0]))
        top = apply(self.T_building_base, np.array([*self.mast_foot_base_m, self.boom_height_m]))
        camera = self.T_building_camera[:3, 3]
        beam_end = np.array([camera[0], camera[1], self.boom_height_m])
        boxes = [
            (*board, np.array([MARKER_BOARD_HALF_M, MARKER_BOARD_HALF_M, 0.001])),
            _box_between(foot, top, 0.06),
            _box_between(top, beam_end, 0.04),
            (camera, self.T_building_camera[:3, :3], np.array([0.06, 0.05, 0.08])),
        ]
        names = ["the building marker's board", "the camera boom's mast", "the camera boom's beam", "the base camera"]
        return names, OrientedBoxes(*(np.array([b[k] for b in boxes]) for k in range(3)))


# The simulated site (``sim.scene``): the robot a little off the building origin the design assumes; the
# building marker on the floor beside the robot, away from the paths of carried blocks (a block carried over
# it would hide part of a tag); the base camera on its boom looking straight down on the work area from 2.4 m,
# a 1280 x 960 camera with a mildly distorting wide lens.
BASE_CAMERA = Camera.from_intrinsics(1150.0, 1150.0, 639.5, 479.5, 1280, 960, dist=(-0.06, 0.02, 0.0, 0.0, 0.0))
SITE_CAMERA_POSITION_M = np.array([1.2, -0.4, 2.4])
SITE_CAMERA_TARGET_M = np.array([1.21, -0.4, 0.0])


def _default_site() -> SiteGeometry:
    T_building_base = T_from_xyzabc([0.02, -0.015, 0.0], [1.5, 0.0, 0.0])
    T_building_camera = look_at(SITE_CAMERA_POSITION_M, SITE_CAMERA_TARGET_M, np.array([1.0, 0.0, 0.0]))
    T_building_marker = make_T(np.diag([1.0, -1.0, -1.0]), [0.74, 0.45, 0.0005])
    return SiteGeometry(T_building_base, T_building_marker, BASE_CAMERA, inv(T_building_base) @ T_building_camera)


DEFAULT_SITE = _default_site()


def _tag_corners(T_building_markers: np.ndarray) -> np.ndarray:
    """(N, 2, 4, 3) corners of each staged block's two tags (marker frame on its top face, z up)."""
    h = BLOCK_TAG_SIZE_M / 2
    local = np.array(
        [[[x + dx, dy, 0.0] for dx, dy in ((-h, -h), (h, -h), (h, h), (-h, h))] for x in (-TAG_OFFSET_M, TAG_OFFSET_M)]
    )
    R, t = T_building_markers[:, :3, :3], T_building_markers[:, :3, 3]
    return np.einsum("nij,tcj->ntci", R, local) + t[:, None, None, :]


def unseen_reasons(site: SiteGeometry, T_building_markers: np.ndarray) -> list[str]:
    """Per staged block (marker frame on its top face), why the base camera would not see both its tags
    ("" when it would)."""
    corners = _tag_corners(np.asarray(T_building_markers, float).reshape(-1, 4, 4))
    in_camera = apply(inv(site.T_building_camera), corners.reshape(-1, 3))
    cam = site.camera
    out = []
    for points in in_camera.reshape(len(corners), 8, 3):
        if np.any(points[:, 2] <= 0.05):
            out.append("behind the base camera")
            continue
        px = cam.project(points).reshape(2, 4, 2)
        lo, hi = IMAGE_MARGIN_PX, np.array([cam.width, cam.height]) - 1 - IMAGE_MARGIN_PX
        if np.any(px < lo) or np.any(px > hi):
            worst = px.reshape(-1, 2)[np.argmax(np.max(np.maximum(lo - px, px - hi).reshape(-1, 2), axis=1))]
            out.append(
                f"outside the base camera's view (a tag corner at pixel ({worst[0]:.0f}, {worst[1]:.0f}) of "
                f"{cam.width} x {cam.height})"
            )
            continue
        side = float(np.min(np.linalg.norm(px - np.roll(px, 1, axis=1), axis=2)))
        out.append("" if side >= MIN_TAG_PX else f"its tags would be {side:.0f} px across, under {MIN_TAG_PX:.0f} px")
    return out


def _columns(boxes: OrientedBoxes, room_m: float = 0.0, across_m: float = 0.0) -> OrientedBoxes:
    """The boxes' floor footprints (grown by ``room_m`` all round and ``across_m`` more across) as tall
    columns, so that their overlap depth is the footprints' (everything here lies level)."""
    half = boxes.half_extents_m + np.array([room_m, room_m + across_m, 0.0])
    half[:, 2] = 10.0
    return OrientedBoxes(boxes.centres_m * [1.0, 1.0, 0.0], boxes.R, half)


def _joined(a: OrientedBoxes, b: OrientedBoxes) -> OrientedBoxes:
    return OrientedBoxes(
        *(
            np.concatenate([x, y])
            for x, y in ((a.centres_m, b.centres_m), (a.R, b.R), (a.half_extents_m, b.half_extents_m))
        )
    )


def _robot_foot(site: SiteGeometry) -> OrientedBoxes:
    T = site.T_building_base
    return OrientedBoxes(T[None, :3, 3], T[None, :3, :3], np.array([[ROBOT_FOOT_HALF_M] * 3]))


def blocked_reasons(site: SiteGeometry, staged: OrientedBoxes, wall: tuple[list[str], OrientedBoxes]) -> list[str]:
    """Per staged block, what it lies on or too close to ("" when clear): a wall block or the marker board,
    within :data:`WALL_ROOM_M` of its footprint (:data:`FINGER_ROOM_M` more beside its long sides), or on
    the floor the robot's base stands on."""
    names, obstacles = site.obstacles()
    wall_names, wall_boxes = wall
    around = _columns(_joined(_joined(_robot_foot(site), obstacles.take(np.array([0]))), wall_boxes))
    labels = ["the robot's base", names[0], *(f"wall block {n}" for n in wall_names)]
    grown = _columns(staged, WALL_ROOM_M, FINGER_ROOM_M)
    out = []
    for i in range(len(grown)):
        depth = overlap_depth_m(grown.take(np.full(len(around), i)), around)
        hit = int(np.argmax(depth))
        out.append("" if depth[hit] <= 0 else f"on or within {WALL_ROOM_M * 1000:.0f} mm of {labels[hit]}")
    return out


def _marker_places_clear(site: SiteGeometry, xy_m: np.ndarray, wall_boxes: OrientedBoxes) -> np.ndarray:
    """For each candidate centre (N, 2) of the marker board (turned as the site has it): is it seen whole
    by the camera, clear of the wall by :data:`WALL_ROOM_M` and off the robot's foot?"""
    n = len(xy_m)
    R = np.broadcast_to(site.T_building_marker[:3, :3], (n, 3, 3))
    board = OrientedBoxes(np.column_stack((xy_m, np.zeros(n))), R, np.full((n, 3), MARKER_BOARD_HALF_M))
    clear = np.ones(n, dtype=bool)
    for others, room in ((wall_boxes, WALL_ROOM_M), (_robot_foot(site), 0.0)):  # beside the foot is fine
        if not len(others):
            continue
        i, k = (a.ravel() for a in np.meshgrid(np.arange(n), np.arange(len(others)), indexing="ij"))
        depth = overlap_depth_m(_columns(board, room).take(i), _columns(others).take(k))
        clear &= ~np.any((depth > 0).reshape(n, -1), axis=1)
    h = MARKER_BOARD_HALF_M
    local = np.array([[x, y, 0.0] for x in (-h, h) for y in (-h, h)]) @ site.T_building_marker[:3, :3].T
    corners = (local[None] + np.column_stack((xy_m, np.full(n, site.T_building_marker[2, 3])))[:, None]).reshape(-1, 3)
    in_camera = apply(inv(site.T_building_camera), corners)
    px = site.camera.project(in_camera).reshape(n, 4, 2)
    size = np.array([site.camera.width, site.camera.height])
    seen = np.all((px >= IMAGE_MARGIN_PX) & (px <= size - 1 - IMAGE_MARGIN_PX), axis=(1, 2))
    return clear & seen & np.all(in_camera[:, 2].reshape(n, 4) > 0.05, axis=1)


def site_for_wall(wall_boxes: OrientedBoxes, site: SiteGeometry = DEFAULT_SITE) -> SiteGeometry:
    """The site with its building marker where the wall leaves it room: where ``site`` has it, or else the
    nearest free place (0.1 m grid) the camera sees whole; ``InputError`` when there is none. On a real site
    the marker is laid and surveyed where the wall will not be; the simulator does the same."""
    if _marker_places_clear(site, site.T_building_marker[None, :2, 3], wall_boxes)[0]:
        return site
    gx, gy = np.meshgrid(np.arange(-25, 26) * 0.1, np.arange(-25, 26) * 0.1, indexing="ij")
    offsets = np.column_stack((gx.ravel(), gy.ravel()))
    offsets = offsets[np.argsort(np.hypot(offsets[:, 0], offsets[:, 1]), kind="stable")]  # (0, 0) first
    xy = site.T_building_marker[:2, 3] + offsets
    clear = np.flatnonzero(_marker_places_clear(site, xy, wall_boxes))
    if not len(clear):
        raise InputError.at(
            TITLE, "the wall leaves no room in the base camera's view for the building marker", "surface"
        )
    if clear[0] == 0:
        return site
    T = site.T_building_marker.copy()
    T[:2, 3] = xy[clear[0]]
    return replace(site, T_building_marker=T)


def limit_reason(arm: ArmModel, q_rad: np.ndarray) -> str:
    """Which axis stands within :data:`JOINT_MARGIN_DEG` of its limit at ``q_rad`` ("" when none): there the
    corrections a run makes to a planned pose (a staged block's pose as the camera sees it, a block moved)
    may ask for more than the axis has left (a folded arm, A3 near 154 deg)."""
    limits = np.degrees(arm.joint_limits_rad)
    q = np.degrees(q_rad)
    for i in range(6):
        for k in (0, 1):
            if abs(q[i] - limits[i, k]) < JOINT_MARGIN_DEG:
                return f"A{i + 1} at {q[i]:.1f} deg, within {JOINT_MARGIN_DEG:.0f} deg of its limit {limits[i, k]:.0f}"
    return ""


def reach_reason(arm: ArmModel, gripper: GripperModel, T_base_tcp: np.ndarray) -> str:
    """Why the arm cannot hold the tool at ``T_base_tcp`` ("" when it can, clear of its joint limits)."""
    T_base_flange = T_base_tcp @ inv(gripper.T_flange_tcp)
    q = arm.ik(T_base_flange)
    if q is not None:
        return limit_reason(arm, q)
    wrist = T_base_flange[:3, 3] - arm.dh[5, 2] * T_base_flange[:3, 2]
    shoulder = arm.fk_frames(arm.home_rad)[1][:3, 3]
    reach = arm.dh[1, 0] + float(np.hypot(arm.dh[2, 0], arm.dh[3, 2]))
    horizontal = float(np.hypot(wrist[0], wrist[1])) - arm.dh[0, 0]
    distance = float(np.hypot(horizontal, wrist[2] - shoulder[2]))
    if distance > reach:
        return f"out of reach: the wrist would be {distance:.3f} m from the shoulder, the arm reaches {reach:.3f} m"
    return beyond_limits_reason(arm, T_base_flange)


def beyond_limits_reason(arm: ArmModel, T_base_flange: np.ndarray) -> str:
    """Which joint limits keep the arm from a flange pose it could reach without them: every configuration
    that reaches it (:meth:`ArmModel.limit_violations`), those passing the fewest degrees beyond their
    limits first. E.g. gripper down 0.5 m from the A1 axis: the arm forward would fold A3 to 165 deg
    (limit 154), reaching back over its base A3 to -135 deg (limit -130)."""
    said: dict[str, float] = {}
    for beyond in arm.limit_violations(T_base_flange):
        text = ", ".join(f"A{i + 1} {math.degrees(v):.1f} deg (limit {math.degrees(lim):.0f})" for i, v, lim in beyond)
        said.setdefault(text, sum(abs(math.degrees(v - lim)) for _, v, lim in beyond))
    if not said:
        return "no inverse-kinematics solution"
    ranked = sorted(said, key=said.__getitem__)
    return "beyond the joint limits in every configuration of the arm: it would need " + "; or ".join(ranked[:3])


def pick_reasons(
    site: SiteGeometry,
    T_building_markers: np.ndarray,
    approach_m: float,
    arm: ArmModel = KR_ARM,
    gripper: GripperModel = KR_GRIPPER,
) -> list[str]:
    """Per staged block (marker frame on its top face), why the arm cannot pick it ("" when it can): the
    tool above it at ``approach_m`` and down on its marker, gripper straight down along the block."""
    out = []
    for T in np.asarray(T_building_markers, float).reshape(-1, 4, 4):
        reasons = (reach_reason(arm, gripper, T_base_tcp) for T_base_tcp in pick_poses(site, T, approach_m))
        out.append(next((r for r in reasons if r), ""))
    return out


def pick_poses(site: SiteGeometry, T_building_marker: np.ndarray, approach_m: float) -> list[np.ndarray]:
    """``T_base_tcp`` of picking the staged block (marker frame on its top face): above it at ``approach_m``,
    then down on its marker."""
    T_base_marker = inv(site.T_building_base) @ T_building_marker
    return [T_base_marker @ make_T(t=(0.0, 0.0, z)) for z in (approach_m, 0.0)]


def wrist_singular_pick(
    site: SiteGeometry,
    T_building_marker: np.ndarray,
    approach_m: float,
    arm: ArmModel = KR_ARM,
    gripper: GripperModel = KR_GRIPPER,
) -> bool:
    """Whether picking the staged block (marker frame on its top face) has the arm's wrist singular, A5
    within :data:`WRIST_MARGIN_DEG` of 0, above it at ``approach_m`` or down on its marker: A4 and A6 turn
    about one axis there, the tool cannot turn about the axis across them, and the simulated KR C4, like
    a real one, turns its wrist round slowly (a grasp 0.1 deg from it stalled 3 mm short of its target;
    gripper down, the wrist is singular about 1.2 m from A1). The default staging keeps clear of it."""
    for T_base_tcp in pick_poses(site, T_building_marker, approach_m):
        q = arm.ik(T_base_tcp @ inv(gripper.T_flange_tcp))
        if q is not None and abs(math.degrees(q[4])) < WRIST_MARGIN_DEG:
            return True
    return False


def staging_reasons(
    site: SiteGeometry,
    T_building_markers: np.ndarray,
    block: BlockSize,
    wall: tuple[list[str], OrientedBoxes],
    approach_m: float,
) -> list[str]:
    """Per staged block (marker frame on its top face), why the run could not use it ("" when it can):
    not seen by the base camera, on or beside the wall or the marker, out of the arm's reach."""
    T = np.asarray(T_building_markers, float).reshape(-1, 4, 4)
    centres = T @ make_T(t=(0.0, 0.0, -block.height_m / 2))
    half = np.tile([block.length_m / 2, block.depth_m / 2, block.height_m / 2], (len(T), 1))
    staged = OrientedBoxes(centres[:, :3, 3], centres[:, :3, :3], half)
    found = [unseen_reasons(site, T), blocked_reasons(site, staged, wall)]
    out = ["; ".join(r for r in reasons if r) for reasons in zip(*found, strict=True)]
    reach = pick_reasons(site, T[[i for i, r in enumerate(out) if not r]], approach_m)
    clear = iter(reach)
    return [r or next(clear) for r in out]


def default_staging(
    count: int,
    block: BlockSize,
    wall: tuple[list[str], OrientedBoxes],
    approach_m: float,
    site: SiteGeometry = DEFAULT_SITE,
) -> list[np.ndarray]:
    """``T_building_marker`` (top face, z up) of ``count`` staged blocks for a design that gives no staging
    area: on the grid of :data:`GRID_ORIGIN_M` and :data:`GRID_PITCH_M`, level and along x, within
    :data:`STAGING_REACH_M` of the A1 axis, the usable
    places (:func:`staging_reasons`) where the wrist is not singular (:func:`wrist_singular_pick`) nearest
    the origin, listed row by row; ``InputError`` at ``staging``
    when fewer than ``count`` are usable."""
    (x0, y0), (dx, dy) = GRID_ORIGIN_M, GRID_PITCH_M
    rows, cols = np.meshgrid(np.arange(-8, 9), np.arange(-25, 26), indexing="ij")
    xy = np.column_stack(((x0 + dx * rows).ravel(), (y0 - dy * cols).ravel()))
    # Only places the camera's footprint on the floor could hold: a cheap bound before the checks.
    reach = np.linalg.norm(xy - site.T_building_base[:2, 3], axis=1)
    inside = np.flatnonzero(
        (reach >= STAGING_REACH_M[0])
        & (reach <= STAGING_REACH_M[1])
        & (np.linalg.norm(xy - site.T_building_camera[:2, 3], axis=1) < site.T_building_camera[2, 3] * 0.8)
    )
    order = inside[np.argsort(np.hypot(*(xy[inside] - GRID_ORIGIN_M).T), kind="stable")]
    chosen: list[int] = []
    for start in range(0, len(order), 4 * max(count, 1)):  # nearest first, in batches: the IK is the cost
        batch = order[start : start + 4 * max(count, 1)]
        T = np.tile(np.eye(4), (len(batch), 1, 1))
        T[:, :2, 3], T[:, 2, 3] = xy[batch], block.height_m
        reasons = staging_reasons(site, T, block, wall, approach_m)
        chosen += [
            int(i)
            for i, T_one, r in zip(batch, T, reasons, strict=True)
            if not r and not wrist_singular_pick(site, T_one, approach_m)
        ]
        if len(chosen) >= count:
            break
    if len(chosen) < count:
        raise InputError.at(
            TITLE,
            f"the simulator's default staging area has room for {len(chosen)} of the {count} blocks the wall needs "
            "(within reach, in the base camera's view, clear of the wall and the marker): give a staging area",
            "staging",
        )
    picked = sorted(chosen[:count], key=lambda i: (xy[i, 0], -xy[i, 1]))
    return [make_T(t=(xy[i, 0], xy[i, 1], block.height_m)) for i in picked]


def free_place(
    site: SiteGeometry,
    wall: tuple[list[str], OrientedBoxes],
    taken_m: np.ndarray,
    block: BlockSize,
    approach_m: float,
    near_m: tuple[float, float],
    yaw_deg: float,
    spacing_m: float = 0.2,
) -> np.ndarray:
    """``T_building_marker`` of a usable place for one more staged block (:func:`staging_reasons`) turned
    by ``yaw_deg``, at least ``spacing_m`` from every point of ``taken_m`` (N, 2), nearest ``near_m`` on a
    5 cm grid: where somebody might put a block down during a run. ``ValueError`` when there is none."""
    gx, gy = np.meshgrid(np.arange(-40, 41) * 0.05, np.arange(-40, 41) * 0.05, indexing="ij")
    xy = np.column_stack((gx.ravel(), gy.ravel())) + near_m
    taken = np.asarray(taken_m, float).reshape(-1, 2)
    apart = np.min(np.linalg.norm(xy[:, None] - taken[None], axis=2), axis=1) >= spacing_m if len(taken) else True
    candidates = xy[np.flatnonzero(apart)]
    candidates = candidates[np.argsort(np.hypot(*(candidates - near_m).T), kind="stable")]
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    for start in range(0, len(candidates), 16):
        T = np.tile(
            make_T(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])), (len(candidates[start : start + 16]), 1, 1)
        )
        T[:, :2, 3], T[:, 2, 3] = candidates[start : start + 16], block.height_m
        for T_one, reason in zip(T, staging_reasons(site, T, block, wall, approach_m), strict=True):
            if not reason:
                return T_one
    raise ValueError("no free usable place for a block on this site")
