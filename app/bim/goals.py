"""Goal points: where a mobile robot stands to inspect each checklist item (second paper, section III-C-2).

The paper's goal (eqs. 1-5, Algorithm 1) stands on the item's normal at the viewing distance that fits the
item in the camera's fields of view, enlarged by the scaling factor `s`, facing it (heading `alpha - 180`);
two consecutive coplanar items closer than `Tr` share one goal. `paper_goal_points` computes exactly that.

`goal_points` does what the paper leaves to chance. It starts every item (and every group of coplanar items
within `Tr`) as close as its face fits the image, and keeps a pose only if the robot can stand there (its
centre free on the map inflated by its footprint, its rectangle clear at the goal's heading), can get there
(reachable from the start on the inflated map, and for its rectangle: `app.navigation.footprint.PoseSpace`,
the base's free poses, as the gateway's pose routes have them; a disc of its half width passes corners and
pockets the 0.93 m long base cannot turn in) and sees the face (every corner in the image, nearly every face
point unoccluded: `app.bim.visibility`). A pose that fails moves back along the normal, then around the item
on arcs, to the nearest that passes (a door or window from either face of its wall); an item without one is
`unreachable` with the reason. `storey_regions` says where on a storey the robot must be set down (parts of
it joined only by stairs, such as two flats, are separate regions, and so are rooms behind a passage a disc of
the robot's width passes but its rectangle cannot turn through), with a start in each. A greedy set cover
then picks the fewest goals that see every reachable item (eq. 5 generalised: any goal may serve any items
it sees), each item from a goal that shows it tall enough for the detector where one can
(`ViewingCamera.detector_min_height_px`: 64 px at the installation model's 416 px, 197 px in the Scout's
1280 x 960 frame; an item only seen smaller is placed again alone, level and tilted, where the base gets
without sliding sideways; one no goal shows so tall is served as before: `_large_enough`), and the visit
order minimises travel (nearest neighbour, then 2-opt).

What the level camera cannot frame from anywhere the robot fits (a tall door or a high window facing a
shallow room: its face's angular height needs a distance the room lacks) is placed again with the PTZ's tilt
(`ViewingCamera.tilt_min_deg` .. `tilt_max_deg`, positive looking down as `PtzMount` has it): each candidate
pose gets the tilt that centres the face, enlarged by s, between the image's top and bottom edges, when that
tilt is within the range, and is kept on the same checks. A goal carries its tilt (`Goal.tilt_rad`); items a
level pose frames keep their level goals, and an item no tilted pose frames either keeps its level reason. A
tilt gains little for a tall door: the vertical field of view (49 degrees on the Scout) must hold the whole
door enlarged by s whichever way the camera points (2.32 m of a 2.11 m door in the Scout's 49 degrees: about
2.5 m before it, more than the duplex's rooms give head-on). Along the room's diagonal the distance is there,
but the side of the door's own opening hides a strip of it: a door or window still without a goal is served
from a pose within 70 degrees of its normal that frames it with the margin s and sees `opening_min_coverage`
(0.8) of its face, the rest hidden by its host wall alone (`_beside_jamb`). A skylight stays unreachable
(`LIES_FLAT`): the PTZ tilts up 30 degrees at most from a camera 1 m up, the faces here are upright, and eqs.
6-7 need the planar lidar's range to the face; no ground robot's pose serves it.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from scipy.sparse.csgraph import connected_components

from app.bim.building import Building, Component
from app.bim.visibility import Occluders, face_of, fills_opening, pixels_of, views_of, visible_parts
from app.core.problems import InputError, InputProblem
from app.navigation.costmap import clearance_m, component_labels, inflate, reachable_from
from app.navigation.footprint import PoseSpace
from app.navigation.grid import OccupancyGrid
from app.navigation.planner import PlanningMap
from app.robots.scout.drive import Pose2D, ScoutBody
from app.robots.scout.ptz import PtzMount
from app.vision.camera import Camera, json_object

# The Scout's PTZ camera and footprint as `app.robots.scout` models them (the paper gives no numbers).
SCOUT_CAMERA_HEIGHT_M = PtzMount().camera_height_m  # 1.0 m: d0, the camera above the floor
SCOUT_CAMERA_FORWARD_M = PtzMount().head_xyz_m[0]  # 0.25 m: the camera ahead of the base's centre
SCOUT_FOOTPRINT_RADIUS_M = ScoutBody().inscribed_radius_m  # 0.35 m, half its width: the map is inflated by it
SCOUT_LENGTH_M, SCOUT_WIDTH_M = ScoutBody().length_m, ScoutBody().width_m  # 0.930 x 0.699 m: it must fit there
PAPER_SCALING_FACTOR = 0.1  # s in eq. 3: a tenth of the item's size as margin in the image
PAPER_SHARING_RADIUS_M = 1.5  # Tr in Algorithm 1
COPLANAR_ANGLE_RAD = math.radians(5.0)  # normals this close count as equal (alpha_i = alpha_i+1)
COPLANAR_OFFSET_M = 0.1  # faces this close along their normal lie in one plane
STEP_M = 0.1  # spacing of the candidate poses along the normal and on the arcs
ARC_STEP_RAD = math.radians(10.0)
ARC_MAX_RAD = math.radians(70.0)  # beyond this the face is seen too obliquely to inspect
MAX_VIEWING_DISTANCE_M = 8.0
# The Scout's PTZ tilt range (positive: looking down), an assumption: the paper gives no numbers.
SCOUT_TILT_MIN_DEG, SCOUT_TILT_MAX_DEG = -30.0, 30.0
TILT_STEP_DEG = 0.1  # a goal's tilt is planned to this resolution, which its JSON (two decimals) holds exactly
_CHUNK = 96  # candidate poses whose views are computed at once, nearest first
OPENING_MIN_COVERAGE = 0.8
"""The share of a door's or window's face a goal may see when its own opening's side hides the rest: one of
the five columns of face samples (`app.bim.visibility`), as much as the BIM filter still judges an item from
(`app.inspection.bim_filter.FilterThresholds.min_visible_share`)."""
PARTIAL_MIN_SHARE = 0.45
"""The share of a door's or window's face a goal that sees it only in part must see (`ViewingCamera`'s
`partial_min_share`): over the BIM filter's `min_partial_share` (0.4), which the pose at the goal and the fine
manoeuvre must still leave in view, itself over the share a detector boxes an item from (the simulated one:
0.35). Duplex's two 1.02 m doors behind a landing's guard rail are seen 48.5-51 % at most; when the simulated
detector boxed only from 50 % (on its 5 x 5 samples, 48 % at those goals) and the filter judged from 50 %,
both came out `needs_review` or `not_installed` while installed."""
OPENING_MAX_OFF_NORMAL_RAD = ARC_MAX_RAD
"""How far off its normal a door or window may be seen past the side of its opening: as far as any candidate
(70 degrees), within the BIM filter's limit for the line of sight to a box
(`app.inspection.bim_filter.FilterThresholds.max_normal_angle_deg`, 75: the robot's pose at the goal and the
fine manoeuvre add a little). At 60 the filter compared the camera's heading instead and refused a door seen
from 70 degrees (duplex, Level 1: the two 0.91 m doors are framed from there alone)."""
DETECTOR_INPUT_PX = 416
"""The side the detector scales a frame's longer side to: the installation model's `image_size_px`
(`models/registry.yaml`, `installation-yolov3-tinyu`), which boxes the doors and windows goals frame."""
DETECTOR_MIN_INPUT_PX = 64.0
"""How tall goals should show an item in the detector's input (`ViewingCamera.detector_min_input_px`): two cells
of the coarser of YOLOv3-tiny's two output grids (stride 32). The installation model boxed none of duplex's
0.82 x 0.76 m casements from the goal they shared with a 2.8 m window 5 m away (50-54 px at 416 px, seeds 0
and 1), and its doors and windows from their own goals (170-270 px there) nearly always."""
SLIDE_FREE_STEP_DEG = 30.0
"""`PoseSpace`'s `max_step_off_heading_deg` for the poses the detector's preference moves an item to: steps
within 30 degrees of the heading's line, forward or back, as a differential drive moves (the least the pose
space allows; every heading has such a neighbouring cell)."""
BASE_MARGIN_M = 0.01
"""The robot's rectangle is grown by this all round for its reachability: the margin of the gateway's tight pose
routes (`ScoutGatewayConfig.tight_lattice_margin_m`), the least it drives with."""


def wrap_rad(angle: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _non_negative(source: dict[str, Any], name: str, default: float, problems: list[InputProblem]) -> float:
    value = source.get(name, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
        problems.append(InputProblem("must be a non-negative number", (name,)))
        return default
    return float(value)


@dataclass(frozen=True)
class ViewingCamera:
    """The robot's camera as goal points need it: intrinsics, mounting and the paper's parameters.

    `height_m` is d0 (camera above the floor, looking level: pan and tilt 0), `forward_m` how far ahead of
    the robot's centre it sits; `scaling_factor` is s, `sharing_radius_m` is Tr; `footprint_radius_m`
    inflates the map (where the robot's centre may go), and its `footprint_length_m` x `footprint_width_m`
    rectangle must be clear of obstacles at the goal's heading; an item must appear at least `min_height_px`
    tall (this bounds how far a goal may move away) and `min_coverage` of its face must be seen; a door or window
    no such pose serves may be served where the side of its own opening hides a strip of it and
    `opening_min_coverage` is seen (:func:`_beside_jamb`), else where a part of it holding
    `partial_min_share` of its face is seen (:func:`_in_part`; 0 turns that off).
    `tilt_min_deg` .. `tilt_max_deg` is the PTZ's tilt range (degrees, positive looking down; 0 must be in
    it), which goals use where the level camera frames an item from nowhere. An item is served, where some
    goal can, from one showing it at least `detector_min_input_px` tall in the detector's input (the frame's
    longer side scaled to `detector_input_px`; :attr:`detector_min_height_px` in the frame); an item no goal
    shows so tall is served as before (0 turns the preference off). The defaults are the Scout's and the
    installation model's.
    """

    camera: Camera
    height_m: float = SCOUT_CAMERA_HEIGHT_M
    forward_m: float = SCOUT_CAMERA_FORWARD_M
    scaling_factor: float = PAPER_SCALING_FACTOR
    sharing_radius_m: float = PAPER_SHARING_RADIUS_M
    footprint_radius_m: float = SCOUT_FOOTPRINT_RADIUS_M
    footprint_length_m: float = SCOUT_LENGTH_M
    footprint_width_m: float = SCOUT_WIDTH_M
    min_height_px: float = 24.0
    min_coverage: float = 0.95
    opening_min_coverage: float = OPENING_MIN_COVERAGE
    partial_min_share: float = PARTIAL_MIN_SHARE
    tilt_min_deg: float = SCOUT_TILT_MIN_DEG
    tilt_max_deg: float = SCOUT_TILT_MAX_DEG
    detector_input_px: float = DETECTOR_INPUT_PX
    detector_min_input_px: float = DETECTOR_MIN_INPUT_PX

    @classmethod
    def from_json(cls, source: str | bytes | dict[str, Any]) -> ViewingCamera:
        """The camera JSON (`K`, `dist`, `width`, `height`), optionally with the fields above; Scout defaults."""
        source = json_object(source, "Invalid camera", "K, dist, width, height")
        camera = Camera.from_json(source)
        problems: list[InputProblem] = []
        defaults = cls(camera)
        values = {
            name: _non_negative(source, name, getattr(defaults, name), problems)
            for name in (
                "height_m",
                "forward_m",
                "scaling_factor",
                "sharing_radius_m",
                "footprint_radius_m",
                "footprint_length_m",
                "footprint_width_m",
                "min_height_px",
                "min_coverage",
                "opening_min_coverage",
                "partial_min_share",
                "detector_input_px",
                "detector_min_input_px",
            )
        }
        for name in ("min_coverage", "opening_min_coverage", "partial_min_share"):
            if values[name] > 1:
                problems.append(InputProblem("must be at most 1", (name,)))
        if values["detector_input_px"] == 0:
            problems.append(InputProblem("must be positive", ("detector_input_px",)))
        tilts = {name: source.get(name, getattr(defaults, name)) for name in ("tilt_min_deg", "tilt_max_deg")}
        for name, value in tilts.items():
            if isinstance(value, bool) or not isinstance(value, int | float) or not -90.0 < value < 90.0:
                problems.append(InputProblem("must be a number of degrees between -90 and 90", (name,)))
            elif (value > 0) if name == "tilt_min_deg" else (value < 0):
                problems.append(InputProblem("the level camera (tilt 0) must be in the tilt range", (name,)))
            else:
                values[name] = float(value)
        if problems:
            raise InputError("Invalid camera", problems)
        return replace(defaults, **values)

    @property
    def detector_min_height_px(self) -> float:
        """`detector_min_input_px` in the frame's pixels: the detector scales the frame's longer side to
        `detector_input_px` (1280 x 960 to 416 px: 64 px there is 197 px here)."""
        c = self.camera
        return self.detector_min_input_px * max(c.width, c.height) / self.detector_input_px

    @property
    def tilt_range_rad(self) -> tuple[float, float]:
        return math.radians(self.tilt_min_deg), math.radians(self.tilt_max_deg)

    def T_base_camera(self, tilt_rad: float = 0.0) -> np.ndarray:
        """The camera's optical frame in the robot's base frame, pan 0, at `tilt_rad` (positive: down)."""
        return PtzMount((self.forward_m, 0.0, self.height_m)).T_base_camera(0.0, tilt_rad)

    def T_building_camera(self, poses: np.ndarray, floor_z_m: float) -> np.ndarray:
        """The camera's optical frame (P, 4, 4), pan 0, with the robot at each of `poses` (P, 3: x, y, yaw,
        the camera level; or P, 4: x, y, yaw, tilt in radians) on the floor at `floor_z_m`; one pose (3,)
        or (4,) gives one (4, 4)."""
        poses = np.asarray(poses, dtype=float)
        c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
        T_building_base = np.zeros((*poses.shape[:-1], 4, 4))
        T_building_base[..., 0, 0], T_building_base[..., 0, 1] = c, -s
        T_building_base[..., 1, 0], T_building_base[..., 1, 1] = s, c
        T_building_base[..., 2, 2] = T_building_base[..., 3, 3] = 1.0
        T_building_base[..., :3, 3] = np.stack([poses[..., 0], poses[..., 1], np.full_like(c, floor_z_m)], -1)
        if poses.shape[-1] == 3:
            return T_building_base @ self.T_base_camera()
        tilts = poses[..., 3].ravel()
        T_base_camera = np.array([self.T_base_camera(float(t)) for t in tilts]).reshape(*poses.shape[:-1], 4, 4)
        return T_building_base @ T_base_camera

    @property
    def half_fov_h_rad(self) -> float:
        """phi_h = FoV_h / 2, on the image's narrower side of the principal point (the image spans -0.5..W-0.5)."""
        c = self.camera
        return math.atan(min(c.cx + 0.5, c.width - 0.5 - c.cx) / c.fx)

    @property
    def half_fov_v_rad(self) -> float:
        """phi_v = FoV_v / 2, on the image's narrower side of the principal point."""
        c = self.camera
        return math.atan(min(c.cy + 0.5, c.height - 0.5 - c.cy) / c.fy)


# --- the paper -----------------------------------------------------------------------------------------------


def alpha_rad(normal: np.ndarray) -> float:
    """Eq. 1: the angle of the item's surface normal from the building's x axis (atan2 for the quadrant)."""
    return math.atan2(float(normal[1]), float(normal[0]))


def paper_viewing_distance_m(top_m: float, width_m: float, camera: ViewingCamera) -> float:
    """Eq. 3 with Algorithm 1's rule `H <= 2 d0 -> H = 2 d0`: d = max(d_v, d_h).

    `top_m` is H = z + h, the item's top above the floor; `width_m` is W. Raising H to 2 d0 makes d_v the
    distance at which the floor below the item enters the level camera's view (the paper's d_min).
    """
    s, d0 = camera.scaling_factor, camera.height_m
    top_m = max(top_m, 2 * d0)
    d_v = (1 + s) * (top_m - d0) / math.tan(camera.half_fov_v_rad)
    d_h = (1 + s) * (width_m / 2) / math.tan(camera.half_fov_h_rad)
    return max(d_v, d_h)


@dataclass(frozen=True)
class PaperGoal:
    """A goal of Algorithm 1: (x_g, y_g, psi) in the building frame (yaw in radians), and the items it covers."""

    pose: tuple[float, float, float]
    items: tuple[str, ...]
    viewing_distance_m: float

    def to_json(self) -> dict[str, Any]:
        return {"pose": list(self.pose), "items": list(self.items), "viewing_distance_m": self.viewing_distance_m}


def _paper_goal(xy: np.ndarray, alpha: float, distance_m: float, items: tuple[str, ...]) -> PaperGoal:
    """Eqs. 2 and 4: the goal `distance_m` out along the normal, heading alpha - 180 degrees."""
    x, y = xy + distance_m * np.array([math.cos(alpha), math.sin(alpha)])
    return PaperGoal((float(x), float(y), wrap_rad(alpha - math.pi)), items, distance_m)


def _same_angle(a: float, b: float) -> bool:
    return abs(wrap_rad(a - b)) <= COPLANAR_ANGLE_RAD


def paper_goal_points(components: Sequence[Component], camera: ViewingCamera, floor_z_m: float) -> list[PaperGoal]:
    """Algorithm 1 over the checklist in its order: items i and i+1 share a goal (eq. 5) when they face the
    same way and their positions are closer than Tr; otherwise item i gets its own (eqs. 2-4)."""
    goals = []
    i = 0
    while i < len(components):
        a = components[i]
        alpha = alpha_rad(a.normal)
        top_a = float(a.position[2]) - floor_z_m + a.height_m
        if i + 1 < len(components):
            b = components[i + 1]
            gap_m = float(np.linalg.norm(np.asarray(b.position[:2]) - np.asarray(a.position[:2])))
            if gap_m < camera.sharing_radius_m and _same_angle(alpha, alpha_rad(b.normal)):
                top = max(top_a, float(b.position[2]) - floor_z_m + b.height_m)  # H_o = max(H_i, H_i+1)
                width = a.width_m / 2 + gap_m + b.width_m / 2  # W_o = W_i / 2 + B_i + W_i+1 / 2
                middle = (np.asarray(a.position[:2]) + np.asarray(b.position[:2])) / 2
                d = paper_viewing_distance_m(top, width, camera)
                goals.append(_paper_goal(middle, alpha, d, (a.guid, b.guid)))
                i += 2
                continue
        d = paper_viewing_distance_m(top_a, a.width_m, camera)
        goals.append(_paper_goal(np.asarray(a.position[:2], dtype=float), alpha, d, (a.guid,)))
        i += 1
    return goals


# --- better than the paper -----------------------------------------------------------------------------------


@dataclass
class Goal:
    """One stop of the robot: its pose (x, y, yaw), the camera's tilt there (radians, positive looking down;
    0: level) and, for each item it serves, the share of the face it sees and the face's height in pixels."""

    pose: tuple[float, float, float]
    items: list[str]
    coverage: dict[str, float]
    height_px: dict[str, float]
    tilt_rad: float = 0.0

    def T_building_camera(self, camera: ViewingCamera, floor_z_m: float) -> np.ndarray:
        """The camera's optical frame at this goal (pan 0, the goal's tilt)."""
        return camera.T_building_camera(np.array([*self.pose, self.tilt_rad]), floor_z_m)

    def to_json(self) -> dict[str, Any]:
        """The goal as JSON: `tilt_deg` in degrees, as rotations are in files and APIs."""
        return {
            "pose": [round(v, 4) for v in self.pose],
            "tilt_deg": round(math.degrees(self.tilt_rad), 2),
            "items": list(self.items),
            "coverage": {g: round(v, 3) for g, v in self.coverage.items()},
            "height_px": {g: round(v, 1) for g, v in self.height_px.items()},
        }

    @classmethod
    def from_json(cls, source: dict[str, Any]) -> Goal:
        """A goal as `to_json` wrote it; one stored without `tilt_deg` (before goals had a tilt) is level."""
        return cls(
            tuple(source["pose"]),  # type: ignore[arg-type]
            list(source["items"]),
            dict(source["coverage"]),
            dict(source["height_px"]),
            math.radians(float(source.get("tilt_deg", 0.0))),
        )


@dataclass
class PaperGoalCheck:
    """One of the paper's goals put to the same checks: can the robot stand there (`free`) and get there
    (`reachable`), and how much of each of its items does it frame and see. `passes`: whether `goal_points`
    would keep it (reachable, every item framed with the margin s and seen to `min_coverage`)."""

    goal: PaperGoal
    free: bool
    reachable: bool
    passes: bool
    framed: dict[str, bool]
    coverage: dict[str, float]
    height_px: dict[str, float]

    def to_json(self) -> dict[str, Any]:
        return {
            **self.goal.to_json(),
            "free": self.free,
            "reachable": self.reachable,
            "passes": self.passes,
            "framed": dict(self.framed),
            "coverage": {g: round(v, 3) for g, v in self.coverage.items()},
            "height_px": {g: round(v, 1) for g, v in self.height_px.items()},
        }


@dataclass
class GoalPlan:
    """Goals in visit order, the items no pose can serve (with the reason), and the paper's goals checked."""

    goals: list[Goal]
    unreachable: list[dict[str, str]]  # {"guid", "reason"}
    travel_m: float  # from the start through every goal, by the path lengths the order was chosen with
    paper_goals: list[PaperGoalCheck] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "goals": [g.to_json() for g in self.goals],
            "unreachable": list(self.unreachable),
            "travel_m": round(self.travel_m, 3),
            "paper_goals": [g.to_json() for g in self.paper_goals],
        }


NO_FREE_POSE = "no free pose in front"
NOT_REACHABLE = "not reachable from start"
BASE_CANNOT_REACH = (
    "the Scout's base cannot get there: no pose that sees it is reachable from the start for its rectangle"
    " (a disc of its width would pass, the rectangle cannot turn or fit on the way)"
)
OCCLUDED = "occluded"
NO_ROOM = "no room in front to frame it"
LIES_FLAT = (
    "not inspected: lies flat (a skylight), and a ground robot inspects upright faces: its planar lidar cannot"
    " range a flat one"
)
OUTSIDE_M = 30.0  # a face whose horizontal ray meets nothing this far looks out of the building


def sides_of(item: Component) -> list[Component]:
    """The faces a robot may inspect `item` from: a door or window from either side of its wall (the face as
    imported, then turned about: the same rectangle midway through the opening), a wall-mounted item from its
    front only."""
    if not fills_opening(item):
        return [item]
    normal = np.asarray(item.normal, dtype=float)
    return [item, replace(item, normal=-normal)]


def facing(item: Component, eye_xyz: np.ndarray) -> Component:
    """`item` with its face's normal toward `eye_xyz` when it may be seen from either side (a door or window,
    :func:`sides_of`); a wall-mounted item as it is."""
    return max(sides_of(item), key=lambda side: float((np.asarray(eye_xyz) - face_of(side, 1).centre) @ side.normal))


def lies_flat(item: Component) -> bool:
    """A door or window deeper than it is tall lies in a roof or floor (a skylight): its face is horizontal."""
    return fills_opening(item) and item.height_m < item.depth_m


@dataclass
class _Site:
    """What every candidate pose is checked against."""

    grid: OccupancyGrid  # the storey's map
    inflated: OccupancyGrid  # inflated by the robot's footprint radius
    reachable: np.ndarray  # (rows, cols) bool
    occluders: Occluders
    camera: ViewingCamera
    floor_z_m: float
    base: PoseSpace  # the free poses of the robot's rectangle on `grid`
    start_labels: np.ndarray  # the components of `base` the robot starts in

    @property
    def camera_z_m(self) -> float:
        return self.floor_z_m + self.camera.height_m

    def standable(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(free, reachable, base_blocked) for robot poses (P, 3): free when the centre is free on the
        inflated map and the robot's rectangle at that heading covers no occupied cell of the map; reachable
        when free and reached from the start both on the inflated map and by the rectangle (its pose at the
        nearest of the pose space's headings, in a component it starts in); base_blocked when free and
        reached on the inflated map, but not by the rectangle."""
        poses = np.asarray(poses, dtype=float)
        poses = poses.reshape(-1, poses.shape[-1])[:, :3]  # a tilt beside the pose changes nothing here
        centre = _cells(self.inflated, poses[:, :2])
        free = _free(self.inflated, centre)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        outline = self._outline()
        x = poses[:, None, 0] + c[:, None] * outline[:, 0] - s[:, None] * outline[:, 1]
        y = poses[:, None, 1] + s[:, None] * outline[:, 0] + c[:, None] * outline[:, 1]
        free &= _free(self.grid, _cells(self.grid, np.stack([x, y], axis=-1))).all(axis=1)
        disc = free & self.reachable[centre[:, 0], centre[:, 1]]
        base = self.base
        heading = np.round(poses[:, 2] / (2 * math.pi / base.headings)).astype(int) % base.headings
        cell = _cells(self.grid, poses[:, :2])
        label = np.where(cell[:, 0] >= 0, base.labels[2 * heading, cell[:, 0], cell[:, 1]], 0)
        rectangle = np.isin(label, self.start_labels) & (label > 0)
        return free, disc & rectangle, disc & ~rectangle

    def _outline(self) -> np.ndarray:
        """Points (K, 2) on the robot's rectangle in its own frame, closer than a cell apart."""
        body = ScoutBody(length_m=self.camera.footprint_length_m, width_m=self.camera.footprint_width_m)
        per_side = math.ceil(max(body.length_m, body.width_m) / self.grid.resolution_m) + 1
        return body.footprint_xy(Pose2D(0.0, 0.0, 0.0), per_side=per_side)

    def cameras(self, poses: np.ndarray) -> np.ndarray:
        """T_building_camera (P, 4, 4) of robot poses (P, 3; or P, 4 with the camera's tilt)."""
        poses = np.asarray(poses, dtype=float)
        return self.camera.T_building_camera(poses.reshape(-1, poses.shape[-1]), self.floor_z_m)

    def sees(self, items: Sequence[Component], poses: np.ndarray) -> np.ndarray:
        """(P,) whether each pose frames every item and sees at least `min_coverage` of each face."""
        T = self.cameras(poses)
        ok = np.ones(len(poses), dtype=bool)
        for item in items:
            views = views_of(item, T[ok], self.camera.camera, self.occluders, self.camera.scaling_factor)
            ok[ok] = views.framed & (views.coverage >= self.camera.min_coverage)
            if not ok.any():
                break
        return ok


def _cells(grid: OccupancyGrid, xy: np.ndarray) -> np.ndarray:
    """Cells (..., 2) of points (..., 2), those off the map as (-1, -1)."""
    ij = grid.cell_of(xy)
    return np.where(grid.inside(ij)[..., None], ij, -1)


def _free(grid: OccupancyGrid, ij: np.ndarray) -> np.ndarray:
    """Whether cells (..., 2) from `_cells` are on the map and free."""
    on_map = ij[..., 0] >= 0
    return on_map & ~grid.occupied[np.where(on_map, ij[..., 0], 0), np.where(on_map, ij[..., 1], 0)]


_BASES: dict[tuple, PoseSpace] = {}
_KEEP_BASES = 4


def base_pose_space(
    grid: OccupancyGrid, camera: ViewingCamera, max_step_off_heading_deg: float | None = None
) -> PoseSpace:
    """The free poses of the robot's rectangle (grown by `BASE_MARGIN_M`) on a storey's `grid`, built once per
    map, footprint and step rule (`PoseSpace`'s `max_step_off_heading_deg`; the last few kept): a mission
    plans a storey's goals many times."""
    key = (
        hashlib.sha1(np.packbits(grid.occupied)).hexdigest(),
        grid.shape,
        grid.resolution_m,
        tuple(grid.origin_xy),
        camera.footprint_length_m,
        camera.footprint_width_m,
        max_step_off_heading_deg,
    )
    if key not in _BASES:
        while len(_BASES) >= _KEEP_BASES:
            _BASES.pop(next(iter(_BASES)))
        _BASES[key] = PoseSpace(
            grid,
            camera.footprint_length_m,
            camera.footprint_width_m,
            margin_m=BASE_MARGIN_M,
            max_step_off_heading_deg=max_step_off_heading_deg,
        )
    return _BASES[key]


def start_components(base: PoseSpace, start_xy: np.ndarray) -> np.ndarray:
    """The components of `base` a robot set down at `start_xy` is in: those of its cell at every heading the
    rectangle fits there; where it fits at none, those of the nearest cell where it fits at some (the
    simulated Scout is set down where it can turn)."""
    grid = base.grid
    i, j = grid.cell_of(np.asarray(start_xy, dtype=float))
    if grid.inside(np.array([i, j])) and base.labels[:, i, j].any():
        return np.unique(base.labels[:, i, j][base.labels[:, i, j] > 0])
    fits = np.argwhere(base.labels.any(axis=0))
    if not len(fits):
        return np.zeros(0, dtype=base.labels.dtype)
    i, j = fits[int(np.argmin(np.linalg.norm(fits - np.array([i, j]), axis=1)))]
    return np.unique(base.labels[:, i, j][base.labels[:, i, j] > 0])


def _candidates(items: Sequence[Component], site: _Site, tilted: bool = False) -> np.ndarray:
    """Robot poses (P, 3) to try for a group of coplanar items, nearest first: the camera on the normal, then
    on arcs around the group, facing it; `tilted`: (P, 4), each with the camera's tilt (:func:`_tilts`),
    those no tilt in range frames left out.

    The first is the closest pose whose level camera fits the group's face with the paper's margin s (eq. 3
    from the actual top and bottom of the face instead of H >= 2 d0); tilted, the closest whose width fits
    (the tilt decides the rest). The farthest still shows the smallest item `min_height_px` tall.
    """
    camera = site.camera
    faces = [face_of(c) for c in items]
    normal = np.mean([f.normal for f in faces], axis=0)
    normal /= np.linalg.norm(normal)
    right = np.array([normal[1], -normal[0], 0.0])
    corners = np.concatenate([f.corners for f in faces])
    along = corners @ right
    plane_m = max(float(f.centre @ normal) for f in faces)
    centre_xy = (normal * plane_m + right * (along.min() + along.max()) / 2)[:2]
    half_width = (along.max() - along.min()) / 2
    above = corners[:, 2].max() - site.camera_z_m
    below = site.camera_z_m - corners[:, 2].min()
    s = camera.scaling_factor
    near = (1 + s) * max(
        0.0 if tilted else above / math.tan(camera.half_fov_v_rad),
        0.0 if tilted else below / math.tan(camera.half_fov_v_rad),
        half_width / math.tan(camera.half_fov_h_rad),
        STEP_M if tilted else 0.0,
    )
    smallest_m = min(c.height_m for c in items)
    far = min(MAX_VIEWING_DISTANCE_M, camera.camera.fy * smallest_m / camera.min_height_px)
    distances = np.arange(near, max(near, far) + 1e-9, STEP_M)
    alpha = math.atan2(normal[1], normal[0])
    on_normal = np.column_stack(
        [centre_xy + np.outer(distances, normal[:2]), np.full(len(distances), wrap_rad(alpha - math.pi))]
    )
    turns = np.arange(ARC_STEP_RAD, ARC_MAX_RAD + 1e-9, ARC_STEP_RAD)
    angles = alpha + np.concatenate([turns, -turns])
    a, r = np.meshgrid(angles, distances)
    a, r = a.ravel(), r.ravel()
    arc_xy = centre_xy + np.column_stack([np.cos(a), np.sin(a)]) * r[:, None]
    on_arcs = np.column_stack([arc_xy, np.mod(a, 2 * math.pi) - math.pi])  # facing the centre: wrap(a - pi)
    first = on_normal[0, :2]
    on_arcs = on_arcs[np.argsort(np.linalg.norm(on_arcs[:, :2] - first, axis=1), kind="stable")]
    cameras = np.concatenate([on_normal, on_arcs])
    ahead = camera.forward_m * np.column_stack([np.cos(cameras[:, 2]), np.sin(cameras[:, 2])])
    poses = np.column_stack([cameras[:, :2] - ahead, cameras[:, 2]])  # the robot's centre behind its camera
    if not tilted:
        return poses
    tilts = _tilts(corners, cameras, site)
    return np.column_stack([poses, tilts])[np.isfinite(tilts)]


def _tilts(corners: np.ndarray, cameras: np.ndarray, site: _Site) -> np.ndarray:
    """The camera's tilt (P,) at each camera position and heading `cameras` (P, 3: x, y, yaw) that centres
    the faces' `corners` (K, 3), enlarged by the margin s about their middle, between the image's top and
    bottom edges; NaN where no tilt in the PTZ's range keeps them inside.

    Tilting about the camera's x axis turns every point's angle in the camera's y-z plane by the tilt, so a
    point at `beta = atan2(drop, ahead)` below the level axis (ahead: its distance along the horizontal
    heading) images at `tan(beta - tilt) fy` from the principal row: it stays inside while
    `-phi_up <= beta - tilt <= phi_down`, the half fields of view above and below the principal point.
    The tilt is rounded to `TILT_STEP_DEG`; the visibility checks decide the rest (the face's width, lens
    distortion, occlusion).
    """
    camera = site.camera
    k = camera.camera
    phi_up = math.atan((k.cy + 0.5) / k.fy)
    phi_down = math.atan((k.height - 0.5 - k.cy) / k.fy)
    middle = (corners.min(axis=0) + corners.max(axis=0)) / 2
    enlarged = middle + (corners - middle) * (1 + camera.scaling_factor)
    heading = np.column_stack([np.cos(cameras[:, 2]), np.sin(cameras[:, 2])])
    ahead = np.einsum("pkj,pj->pk", enlarged[None, :, :2] - cameras[:, None, :2], heading)
    drop = site.camera_z_m - enlarged[None, :, 2]
    beta = np.arctan2(drop, ahead)
    low, high = beta.max(axis=1) - phi_down, beta.min(axis=1) + phi_up  # the tilts that keep every corner in
    tilt_min, tilt_max = camera.tilt_range_rad
    step = math.radians(TILT_STEP_DEG)
    tilt = np.clip(np.round((low + high) / 2 / step) * step, tilt_min, tilt_max)
    ok = (ahead > 0).all(axis=1) & (low <= tilt + 1e-9) & (tilt <= high + 1e-9)
    return np.where(ok, tilt, np.nan)


def _first_seeing(items: Sequence[Component], poses: np.ndarray, site: _Site) -> int | None:
    """Index of the first of `poses` that sees all `items`, checked a chunk at a time."""
    for start in range(0, len(poses), _CHUNK):
        ok = site.sees(items, poses[start : start + _CHUNK])
        if ok.any():
            return start + int(np.argmax(ok))
    return None


def _place(
    items: Sequence[Component], site: _Site, explain: bool = True, tilted: bool = False
) -> tuple[np.ndarray | None, str]:
    """The nearest passing pose for `items` (x, y, yaw; `tilted`: with the camera's tilt, x, y, yaw, tilt),
    or None and (with `explain`) why there is none: the poses that would see them are reachable for a disc
    but not for the robot's rectangle, or unreachable, or none of them is free, or there are none."""
    poses = _candidates(items, site, tilted)
    free, reachable, base_blocked = site.standable(poses)
    found = _first_seeing(items, poses[reachable], site)
    if found is not None:
        return poses[reachable][found], ""
    if not explain:
        return None, ""
    if _first_seeing(items, poses[base_blocked], site) is not None:
        return None, BASE_CANNOT_REACH
    if _first_seeing(items, poses[free & ~reachable & ~base_blocked], site) is not None:
        return None, NOT_REACHABLE
    if _first_seeing(items, poses[~free], site) is not None:
        return None, NO_FREE_POSE
    if not len(poses):
        return None, NO_ROOM
    return None, NO_ROOM if _no_room_in_front(items, poses[0], site) else OCCLUDED


def _beside_jamb(item: Component, site: _Site, building: Building) -> tuple[np.ndarray, float, float] | None:
    """A pose (level, else tilted) the robot reaches from which it frames a door or window with the margin s
    and sees `opening_min_coverage` of its face, where everything but its host wall leaves `min_coverage`
    of it in view: a tall door over a shallow room is framed only obliquely (the room's diagonal gives the
    distance a 2.1 m door needs in a 49 degree vertical field of view), and there the side of the door's
    own opening hides a strip of it; nothing else may. Of the candidates within `OPENING_MAX_OFF_NORMAL_RAD`
    of its normal that pass, the one whose camera looks most squarely at the face (the side of the opening
    hides least), the nearer on a tie. The pose (x, y, yaw[, tilt]), the share of the face seen and its
    height in pixels; None when there is none."""
    relaxed = replace(site, camera=replace(site.camera, min_coverage=site.camera.opening_min_coverage))
    unhosted = replace(site, occluders=Occluders([e for e in building.elements if e.guid != item.host_guid]))
    for tilted in (False, True):
        passing = []
        for side in sides_of(item):
            poses = _candidates([side], site, tilted)
            poses = poses[site.standable(poses)[1]]
            if len(poses):
                ok = relaxed.sees([side], poses) & unhosted.sees([side], poses)
                passing += [(side, pose) for pose in poses[ok]]
        passing = [found for found in passing if _off_normal_rad(*found, site) <= OPENING_MAX_OFF_NORMAL_RAD + 1e-9]
        if passing:
            side, pose = min(passing, key=lambda found: _off_normal_rad(*found, site))
            views = views_of(side, site.cameras(pose[None]), site.camera.camera, site.occluders)
            return pose, float(views.coverage[0]), float(views.height_px[0])
    return None


PARTIAL_MIN_WIDTH = 0.85
"""How much of the face's width that part must span: both sides of the leaf or pane in view, so the box fixes
the item along its wall; 0.85, not 1, since an opening narrower than the door the BIM sizes with its casing
hides its edges (duplex: 0.86 m openings for 1.02 m doors, 0.91 of the width in view at best)."""
PART_FRACTIONS = ((0.5, 1.0), (0.0, 0.5))
"""The parts of a face (fractions of its height from the bottom) that :func:`_in_part` frames: the upper half
(over a guard rail or a counter), then the lower half."""


def _in_part(item: Component, site: _Site) -> tuple[np.ndarray, float, float] | None:
    """A pose (x, y, yaw, tilt) the robot reaches from which it sees a large part of a door or window that no
    pose frames whole (a guard rail before one face, a tall door over a shallow room): the camera framing
    its upper or lower half (:data:`PART_FRACTIONS`, :func:`_candidates` with the tilt), within
    `OPENING_MAX_OFF_NORMAL_RAD` of its normal, where the part of its face in view
    (:func:`app.bim.visibility.visible_part`) holds `partial_min_share` of it, spans `PARTIAL_MIN_WIDTH` of
    its width and stands `min_height_px` tall in the image. The largest such part, the nearer pose on a tie;
    with its share and its height in pixels (the fine manoeuvre's anchor: the box is of that part). None
    when there is none."""
    camera = site.camera
    best: tuple[np.ndarray, float, float] | None = None
    for side in sides_of(item):
        face = face_of(side, samples_per_side=1)
        for low, high in PART_FRACTIONS:
            bottom = np.asarray(side.position, dtype=float) + np.array([0.0, 0.0, low * side.height_m])
            half = replace(side, position=bottom, height_m=(high - low) * side.height_m)
            poses = _candidates([half], site, tilted=True)
            poses = poses[site.standable(poses)[1]] if len(poses) else poses
            poses = np.array([p for p in poses if _off_normal_rad(side, p, site) <= OPENING_MAX_OFF_NORMAL_RAD + 1e-9])
            if not len(poses):
                continue
            T = site.cameras(poses)
            parts = visible_parts(side, T, camera.camera, site.occluders)
            for pose, T_pose, part in zip(poses, T, parts, strict=True):
                if part is None or part.share < camera.partial_min_share:
                    continue
                if part.width_m < PARTIAL_MIN_WIDTH * side.width_m - 1e-9 or (best and part.share <= best[1]):
                    continue
                (r0, r1), (u0, u1) = part.right_m, part.up_m
                corners = [face.centre + r * face.right + np.array([0.0, 0.0, u]) for r in (r0, r1) for u in (u0, u1)]
                v = pixels_of(np.array(corners), T_pose, camera.camera)[0, :, 1]
                if np.isfinite(v).all() and v.max() - v.min() >= camera.min_height_px:
                    best = (pose, part.share, float(v.max() - v.min()))
    return best


def _off_normal_rad(side: Component, pose: np.ndarray, site: _Site) -> float:
    """The angle between the face's normal and the horizontal line from its centre to the camera at `pose`."""
    face = face_of(side, samples_per_side=1)
    camera_xy = site.cameras(pose[None])[0, :2, 3]
    toward = camera_xy - face.centre[:2]
    return math.acos(float(np.clip(toward @ face.normal[:2] / np.linalg.norm(toward), -1.0, 1.0)))


def _no_room_in_front(items: Sequence[Component], first: np.ndarray, site: _Site) -> bool:
    """Whether the robot can stand right in front of the item's face, but something stands between the face
    and the nearest camera position that frames it (the first candidate's): the space in front is too
    shallow to fit the item in the image (a tall door facing a small room)."""
    face = face_of(items[0], samples_per_side=1)
    heading = np.array([math.cos(first[2]), math.sin(first[2])])
    camera_xy = first[:2] + site.camera.forward_m * heading
    before_face = np.array([*(face.centre[:2] + 0.01 * face.normal[:2]), site.camera_z_m])
    camera_at = np.array([*camera_xy, site.camera_z_m])
    if not site.occluders.blocked(before_face[None], camera_at[None], items[0])[0]:
        return False
    nearer = np.arange(STEP_M, float((camera_xy - face.centre[:2]) @ face.normal[:2]), STEP_M)
    cameras_xy = face.centre[:2] + np.outer(nearer, face.normal[:2])
    poses = np.column_stack([cameras_xy - site.camera.forward_m * heading, np.full(len(nearer), first[2])])
    _, reachable, base_blocked = site.standable(poses)
    return bool((reachable | base_blocked).any())  # room enough for the robot, whether its rectangle gets there


def _looks_out(item: Component, site: _Site) -> bool:
    """Whether the horizontal ray out of `item`'s face meets nothing within `OUTSIDE_M`: it faces outdoors."""
    face = face_of(item, samples_per_side=1)
    origin = face.centre + 0.05 * face.normal
    return not bool(site.occluders.blocked(origin[None], (origin + OUTSIDE_M * face.normal)[None], item)[0])


def _reason(item: Component, by_side: list[tuple[int, str]], site: _Site) -> str:
    """Why no pose serves `item`: the one reason, or for a door or window each side's, its sides named
    `inside` and `outside` when exactly one of them faces outdoors (else `front`, its normal's side, and
    `back`)."""
    if len({reason for _, reason in by_side}) == 1:
        return by_side[0][1]
    outdoors = [_looks_out(side, site) for side in sides_of(item)]
    names = ("outside", "inside") if outdoors == [True, False] else ("inside", "outside")
    if outdoors.count(True) != 1:
        names = ("front", "back")
    return "; ".join(f"{names[side]}: {reason}" for side, reason in by_side)


def _check_paper_goal(goal: PaperGoal, components: Sequence[Component], site: _Site) -> PaperGoalCheck:
    pose = np.array([goal.pose])
    free, reachable, _ = (bool(v[0]) for v in site.standable(pose))
    T = site.cameras(pose)
    items = [c for c in components if c.guid in goal.items]
    views = [views_of(c, T, site.camera.camera, site.occluders, site.camera.scaling_factor) for c in items]
    seen = all(bool(v.framed[0]) and v.coverage[0] >= site.camera.min_coverage for v in views)
    return PaperGoalCheck(
        goal,
        free,
        reachable,
        reachable and seen,
        {c.guid: bool(v.framed[0]) for c, v in zip(items, views, strict=True)},
        {c.guid: float(v.coverage[0]) for c, v in zip(items, views, strict=True)},
        {c.guid: float(v.height_px[0]) for c, v in zip(items, views, strict=True)},
    )


def coplanar_groups(components: Sequence[Component], sharing_radius_m: float) -> list[list[int]]:
    """Indices of items facing the same way in one plane, linked by gaps under `sharing_radius_m` (eq. 5's
    "coplanar and close", for any number of items); only groups of two or more."""
    faces = [face_of(c, samples_per_side=1) for c in components]
    alphas = np.array([alpha_rad(c.normal) for c in components])
    centres = np.array([f.centre for f in faces]).reshape(-1, 3)
    normals = np.array([f.normal for f in faces]).reshape(-1, 3)
    positions = np.array([np.asarray(c.position[:2], dtype=float) for c in components]).reshape(-1, 2)
    same_way = np.abs(np.mod(alphas[:, None] - alphas[None] + math.pi, 2 * math.pi) - math.pi) <= COPLANAR_ANGLE_RAD
    in_plane = np.abs(np.einsum("ijk,ik->ij", centres[None] - centres[:, None], normals)) <= COPLANAR_OFFSET_M
    close = straight_lengths(positions) < sharing_radius_m
    count, labels = connected_components(same_way & in_plane & close, directed=False)
    groups = [np.flatnonzero(labels == k).tolist() for k in range(count)]
    return [g for g in groups if len(g) > 1]


def _targets(components: Sequence[Component], sharing_radius_m: float) -> list[list[int]]:
    """Item sets to place a goal for: each item, each coplanar group, and neighbouring pairs along it."""
    targets = [[i] for i in range(len(components))]
    for group in coplanar_groups(components, sharing_radius_m):
        face = face_of(components[group[0]], samples_per_side=1)
        along = sorted(group, key=lambda i: float(np.asarray(components[i].position) @ face.right))
        targets.append(along)
        if len(along) > 2:
            targets.extend([a, b] for a, b in itertools.pairwise(along))
    return targets


def _large_enough(
    poses: np.ndarray,
    sees: np.ndarray,
    coverage: np.ndarray,
    height_px: np.ndarray,
    components: Sequence[Component],
    site: _Site,
    start_xy: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The poses (P, 4) and their (sees, coverage, height_px), each (P, items), with the poses that show an item
    the others show too small for the detector (`ViewingCamera.detector_min_height_px`) added, and `large`:
    which pose shows which item so tall. An item seen, but from no pose so large, is placed again alone, level
    and tilted (:func:`_place`), each pose kept where it shows it so large. The set cover serves an item
    from a pose in `large` where it has one (a casement beside a large window no longer rides along on the
    window's goal 5 m away), else from any that sees it, as before.

    A pose counts in `large` only where the base reaches it without sliding sideways (`site`'s pose space
    with steps along the heading, `SLIDE_FREE_STEP_DEG`: the gateway's pose routes drive forward or back),
    since such a goal replaces one the base got to: on duplex's Level 2 the nearest poses before two
    casements stand in a strip the base enters only sideways, and the gateway refused them."""
    camera = site.camera
    min_px = camera.detector_min_height_px
    if min_px <= 0:
        return poses, sees, coverage, height_px, sees
    strict_base = base_pose_space(site.grid, camera, SLIDE_FREE_STEP_DEG)
    strict = replace(site, base=strict_base, start_labels=start_components(strict_base, start_xy))
    large = sees & (height_px >= min_px) & strict.standable(poses)[1][:, None]
    found, placed_for = [], []
    for j in np.flatnonzero(sees.any(axis=0) & ~large.any(axis=0)):
        for side in sides_of(components[j]):
            for tilted in (False, True) if camera.tilt_min_deg < 0 or camera.tilt_max_deg > 0 else (False,):
                pose = _place([side], strict, explain=False, tilted=tilted)[0]
                if pose is not None:
                    found.append(pose if len(pose) == 4 else [*pose, 0.0])
                    placed_for.append(j)
    if not found:
        return poses, sees, coverage, height_px, large
    more = _views(np.array(found), components, site)
    keep = [r for r, j in enumerate(placed_for) if more[2][r, j] >= min_px]
    more_large = more[0][keep] & (more[2][keep] >= min_px)
    stacked = (np.vstack([a, b[keep]]) for a, b in zip((sees, coverage, height_px), more, strict=True))
    return np.vstack([poses, np.array(found)[keep]]), *stacked, np.vstack([large, more_large])


def _set_cover(sees: np.ndarray, height_px: np.ndarray) -> list[tuple[int, list[int]]]:
    """Greedy set cover: repeatedly the pose that sees most items not yet served (ties: larger images).

    `sees` and `height_px` are (poses, items); returns (pose index, items it serves) in the order picked.
    """
    left = sees.any(axis=0)
    picked = []
    while left.any():
        gain = (sees & left).sum(axis=1)
        size = np.where(sees & left, height_px, 0.0).sum(axis=1)
        best = int(np.lexsort((-size, -gain))[0])
        served = np.flatnonzero(sees[best] & left)
        picked.append((best, served.tolist()))
        left[served] = False
    return picked


def _route_length(route: Sequence[int], lengths: np.ndarray) -> float:
    return float(sum(lengths[a, b] for a, b in itertools.pairwise(route)))


def _two_opt(route: list[int], lengths: np.ndarray) -> list[int]:
    """2-opt on an open route whose first stop (the start) stays first.

    An extra stop at distance 0 from every other closes the route, so reversing a stretch that reaches the
    end is one more 2-opt move.
    """
    n = len(lengths)
    closed = np.zeros((n + 1, n + 1))
    closed[:n, :n] = lengths
    route = [*route, n]
    improved = True
    while improved:
        improved = False
        for i in range(1, len(route) - 2):
            for k in range(i + 1, len(route) - 1):
                a, b, c, d = route[i - 1], route[i], route[k], route[k + 1]
                if closed[a, c] + closed[b, d] < closed[a, b] + closed[c, d] - 1e-9:
                    route[i : k + 1] = route[i : k + 1][::-1]
                    improved = True
    return route[:-1]


def visit_order(lengths: np.ndarray) -> list[int]:
    """The order of stops 1..n from stop 0 that travels least: nearest neighbour then 2-opt, and the given
    order then 2-opt, whichever is shorter (so never longer than the given order)."""
    n = len(lengths)
    route = [0]
    left = set(range(1, n))
    while left:
        nearest = min(left, key=lambda j: (lengths[route[-1], j], j))
        route.append(nearest)
        left.remove(nearest)
    routes = [_two_opt(route, lengths), _two_opt(list(range(n)), lengths)]
    return min(routes, key=lambda r: _route_length(r, lengths))[1:]


def straight_lengths(points_xy: np.ndarray) -> np.ndarray:
    """Straight-line distances (n, n) between points (n, 2)."""
    points_xy = np.asarray(points_xy, dtype=float)
    return np.linalg.norm(points_xy[:, None] - points_xy[None], axis=-1)


def path_lengths(grid: OccupancyGrid, points_xy: np.ndarray, robot_radius_m: float) -> np.ndarray:
    """Lengths (n, n) of the navigation planner's routes between points (n, 2) on the storey's `grid`."""
    planning_map = PlanningMap(grid, robot_radius_m=robot_radius_m)
    lengths = np.zeros((len(points_xy), len(points_xy)))
    for i, j in itertools.combinations(range(len(points_xy)), 2):
        lengths[i, j] = lengths[j, i] = planning_map.plan(points_xy[i], points_xy[j]).length_m
    return lengths


def _floor_z_m(building: Building, storey: str) -> float:
    for s in building.storeys:
        if s.name == storey:
            return s.elevation_m
    names = ", ".join(s.name for s in building.storeys)
    raise InputError.at("Unknown storey", f"no storey {storey!r} in the model (storeys: {names})", "storey")


def items_to_inspect(
    building: Building, guids: Sequence[str] | None, storey: str | None
) -> tuple[str, list[Component]]:
    """The checklist's storey and components: `guids` in their order (on `storey`, or on the first one's), or
    without them every component of `storey` (which may be left out when one storey alone has components)."""
    by_guid = {c.guid: c for c in building.components}
    if guids:
        unknown = [InputProblem(f"no component {g!r} in the model", ("items", i)) for i, g in enumerate(guids)
                   if g not in by_guid]  # fmt: skip
        if unknown:
            raise InputError("Unknown items", unknown)
        components = [by_guid[g] for g in guids]
        return storey or components[0].storey or "", components
    if storey is None:
        storeys = sorted({c.storey for c in building.components if c.storey}, key=str)
        if len(storeys) != 1:
            raise InputError.at("Which storey?", f"name one of the storeys with components: {storeys}", "storey")
        storey = storeys[0]
    _floor_z_m(building, storey)  # refuses an unknown storey
    components = [c for c in building.components if c.storey == storey]
    if not components:
        raise InputError.at("Nothing to inspect", f"storey {storey!r} has no components", "storey")
    return storey, components


FACING_M = 3.0  # how far before an item's face the free region it faces is looked for
TURN_CLEARANCE_M = 0.05
"""A part's start keeps the robot's turning circle this far from the walls (`sim.inspection_mission.turning_start`
sets the simulated Scout down so)."""


PART_FACTOR = 2.0
"""An item leaves the start's part of a region (:func:`_base_parts`) for a part whose poses stand in more than
this many times as many of the cells before it. Where both hold few, the start's sees it off its normal:
duplex Level 2's 1.02 m door ...R4 has 6 such cells in the 0.9 m passage beside the stairwell's guard rail
and 9 in the 1.6 m deep room behind it, which cannot frame it; the start's part sees 48.5 % of it from the
landing, 40 degrees off its normal."""


def _faced_cells(grid: OccupancyGrid, item: Component) -> np.ndarray:
    """Cells (K, 2) before `item`'s face: along its normal, beyond its own wall and up to the next obstacle on
    the map or `FACING_M`; both ways for a door or window."""
    found = [np.zeros((0, 2), dtype=int)]
    for side in sides_of(item):
        face = face_of(side, samples_per_side=1)
        ij = _cells(grid, face.centre[:2] + np.outer(np.arange(0.0, FACING_M, grid.resolution_m), face.normal[:2]))
        blocked = ~_free(grid, ij)
        out = int(np.argmin(blocked)) if not blocked.all() else len(blocked)  # past its own wall
        ahead = np.flatnonzero(blocked[out:])
        found.append(ij[out : out + (int(ahead[0]) if len(ahead) else len(ij))])
    return np.concatenate(found)


def _faced_labels(grid: OccupancyGrid, labels: np.ndarray, item: Component) -> set[int]:
    """Labels of the free regions (of the inflated map) `item` faces (:func:`_faced_cells`)."""
    stretch = _faced_cells(grid, item)
    return set(labels[stretch[:, 0], stretch[:, 1]].tolist()) - {0}


def _distance_before(item: Component, cells_xy: np.ndarray) -> float:
    """The distance from `item`'s face to the nearest of `cells_xy` (K, 2) before one of its faces."""
    best = math.inf
    for side in sides_of(item):
        face = face_of(side, samples_per_side=1)
        offset = cells_xy - face.centre[:2]
        before = offset @ face.normal[:2] > 0
        if before.any():
            best = min(best, float(np.linalg.norm(offset[before], axis=1).min()))
    return best


def storey_regions(
    grid: OccupancyGrid, camera: ViewingCamera, components: Sequence[Component]
) -> list[tuple[np.ndarray, list[Component]]]:
    """The parts of a storey a robot must be set down in to inspect `components`, with a start in each: the
    free regions of the map inflated by its footprint that the items face (two flats of one storey, joined
    only by their stairs, are two), each split further by the parts of it the robot's rectangle reaches
    (:func:`_base_parts`: on duplex's Level 1 the rooms past a 0.75 m passage). Each item goes to the region
    it faces that the most items face, indoor regions (not reaching the map's edge) first and the larger on a
    tie; an item that faces none indoors (furniture before it) to the nearest of those the others face, if
    within `FACING_M` before it; each start is the region's cell nearest to its items' centroid, or the
    nearest cell to it where the robot turns on the spot (a part split off: :func:`_base_parts`). Its goal
    plan says why an item is unreachable from there. In the order of each region's first item."""
    labels = component_labels(inflate(grid, camera.footprint_radius_m))
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    if not sizes.any():
        raise InputError.at("No start", "the storey's map has no free cell for the robot", "start")
    faced = [_faced_labels(grid, labels, c) for c in components]
    votes = np.bincount([k for f in faced for k in f], minlength=len(sizes))
    edge = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    indoors = np.ones(len(sizes), dtype=bool)
    indoors[edge] = False  # a region reaching the map's edge is outdoors
    rank = {k: (indoors[k], votes[k], sizes[k]) for k in range(1, len(sizes))}
    chosen = [max(f, key=rank.__getitem__) if f else None for f in faced]
    inside = sorted({k for k in chosen if k is not None and indoors[k]})
    cells = {k: grid.centre_of(np.argwhere(labels == k)) for k in {*inside, *chosen, int(np.argmax(sizes))} - {None}}
    regions: dict[int, list[Component]] = {}
    for item, k in zip(components, chosen, strict=True):
        if k is None or not indoors[k]:  # something stands before it indoors: the nearest region it faces
            near = min(inside, key=lambda r: _distance_before(item, cells[r]), default=None)
            k = near if near is not None and _distance_before(item, cells[near]) < FACING_M else k
        regions.setdefault(int(np.argmax(sizes)) if k is None else k, []).append(item)
    base = base_pose_space(grid, camera)
    out = []
    for k, items in regions.items():
        start = cells[k][int(np.argmin(np.linalg.norm(cells[k] - _centroid(items), axis=1)))]
        out += _base_parts(grid, base, labels == k, start, items)
    return out


def _centroid(items: Sequence[Component]) -> np.ndarray:
    return np.mean([np.asarray(c.position[:2], dtype=float) for c in items], axis=0)


def _base_parts(
    grid: OccupancyGrid, base: PoseSpace, region: np.ndarray, start: np.ndarray, items: Sequence[Component]
) -> list[tuple[np.ndarray, list[Component]]]:
    """One region's items split by the parts of it the robot's rectangle can reach (the components of its pose
    space `base`): a disc of its width passes a 0.75 m passage that the 0.93 m long base cannot turn into, so
    the rooms behind it are a leg of their own, the robot set down there. An item stays with `start` unless
    a component the robot can turn in holds a pose in more of the cells it faces (:func:`_faced_cells`) than
    the start's components do (duplex, Level 2: of the 80 cells before the 0.91 m door ...$i, 45 on the
    landing hold a pose of such a component, 2 one of the start's); else it goes to the one of those components
    that the most of the region's items face so (the larger on a tie), started at that component's cell
    nearest its items' centroid where the robot can turn on the spot with a margin (`TURN_CLEARANCE_M`, as
    the simulated Scout is set down), or where it can turn at all. The start's part first, the others in
    their first item's order."""
    turns = np.where((base.labels > 0).all(axis=0) & region, base.labels[0], 0)  # a cell to turn on: its label
    sizes = np.bincount(turns.ravel())
    sizes[0] = 0
    at_start = start_components(base, start)
    faced = []
    for item in items:
        stretch = _faced_cells(grid, item)
        labels = base.labels[:, stretch[:, 0], stretch[:, 1]]  # (headings, cells)
        cells_of = {m: int((labels == m).any(axis=0).sum()) for m in np.unique(labels).tolist() if m}
        of_start = int(np.isin(labels, at_start).any(axis=0).sum())
        faced.append({m for m, n in cells_of.items() if n > PART_FACTOR * of_start and m < len(sizes) and sizes[m]})
    votes = np.bincount([m for f in faced for m in f], minlength=len(sizes))
    parts: dict[int, list[Component]] = {0: []}
    for item, found in zip(items, faced, strict=True):
        parts.setdefault(max(found, key=lambda m: (votes[m], sizes[m])) if found else 0, []).append(item)
    roomy = turning_room(grid)
    out = [(room_to_turn(grid, start, roomy & np.isin(turns, at_start)), parts.pop(0))] if parts[0] else []
    for m, part in parts.items():
        cells = np.argwhere((turns == m) & roomy)
        cells = cells if len(cells) else np.argwhere(turns == m)
        xy = grid.centre_of(cells)
        out.append((xy[int(np.argmin(np.linalg.norm(xy - _centroid(part), axis=1)))], part))
    return out


def turning_room(grid: OccupancyGrid) -> np.ndarray:
    """The cells (rows, cols) where the robot can turn on the spot, its turning circle `TURN_CLEARANCE_M`
    clear of the walls."""
    return clearance_m(grid) >= ScoutBody().circumscribed_radius_m + TURN_CLEARANCE_M


def room_to_turn(grid: OccupancyGrid, start: np.ndarray, roomy: np.ndarray) -> np.ndarray:
    """``start``, or, where the robot set down there cannot turn on the spot, the nearest of the ``roomy``
    cells (where it can, in the parts its rectangle reaches from the start). Duplex's Level 2: the cell
    nearest the west flat's items is in the 0.9 m passage between the stairwell's guard rail and a wall; the
    nearest cell to turn on, across that wall, is in a room the rectangle cannot leave for the other goals
    (the simulated Scout set down there reached none of them)."""
    cell = grid.cell_of(np.asarray(start, dtype=float))
    if not roomy.any() or (grid.inside(cell) and roomy[tuple(cell)]):
        return start
    xy = grid.centre_of(np.argwhere(roomy))
    return xy[int(np.argmin(np.linalg.norm(xy - start, axis=1)))]


def default_start(grid: OccupancyGrid, camera: ViewingCamera, components: Sequence[Component]) -> np.ndarray:
    """A start for when none is given: in the free region of the map inflated by the robot's footprint that
    most of the items face (:func:`storey_regions`), its cell nearest to their centroid."""
    regions = storey_regions(grid, camera, components)
    return max(regions, key=lambda region: len(region[1]))[0]


def _views(
    poses: np.ndarray, components: Sequence[Component], site: _Site
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sees, coverage, height_px), each (poses, items), for robot poses (P, 4: x, y, yaw, tilt): whether
    the pose frames the item with the margin s and sees `min_coverage` of its face, the share it sees and
    its height in pixels (0 where it does not see it)."""
    sees = np.zeros((len(poses), len(components)), dtype=bool)
    coverage = np.zeros(sees.shape)
    height_px = np.zeros(sees.shape)
    if len(poses):
        T = site.cameras(poses)
        camera = site.camera
        for j, item in enumerate(components):
            for side in sides_of(item):  # a pose faces one side at most: it sees the item by that side
                views = views_of(side, T, camera.camera, site.occluders, camera.scaling_factor)
                ok = views.framed & (views.coverage >= camera.min_coverage)
                sees[:, j] |= ok
                coverage[ok, j], height_px[ok, j] = views.coverage[ok], views.height_px[ok]
    return sees, coverage, height_px


def goal_points(
    building: Building,
    components: Sequence[Component],
    grid: OccupancyGrid,
    camera: ViewingCamera,
    *,
    start_xy: Sequence[float],
    storey: str,
    travel: Literal["path", "straight"] = "path",
) -> GoalPlan:
    """Goals that see every item of `components` (all on `storey`, whose map is `grid`) from poses the robot,
    starting at `start_xy`, can reach; in the order that travels least.

    The order minimises the lengths of the planner's routes between the goals (`travel="path"`), or of
    straight lines (`"straight"`, cheaper: no route is planned).
    """
    floor_z_m = _floor_z_m(building, storey)
    problems = [
        InputProblem(f"{c.guid} is on storey {c.storey!r}, not {storey!r}", ("items", i))
        for i, c in enumerate(components)
        if c.storey != storey
    ]
    first: dict[str, int] = {}
    for i, c in enumerate(components):
        if first.setdefault(c.guid, i) != i:
            problems.append(InputProblem(f"{c.guid} is listed twice (first at {first[c.guid]})", ("items", i)))
    if problems:
        raise InputError("Invalid items", problems)
    inflated = inflate(grid, camera.footprint_radius_m)
    start = np.asarray(start_xy, dtype=float).reshape(2)
    reachable = reachable_from(inflated, start)  # InputError when the start is not free
    base = base_pose_space(grid, camera)
    site = _Site(
        grid, inflated, reachable, Occluders(building.elements), camera, floor_z_m, base, start_components(base, start)
    )
    paper = paper_goal_points(components, camera, floor_z_m)

    flat = {j for j, c in enumerate(components) if lies_flat(c)}
    poses, reasons = [], {}
    for target in _targets(components, camera.sharing_radius_m):
        if flat.intersection(target):
            continue
        sides = [sides_of(components[i]) for i in target]
        for side, items in enumerate(zip(*sides, strict=False)):  # both faces only when every item has two
            pose, reason = _place(items, site, explain=len(target) == 1)  # only an item alone has a reason
            if pose is not None:
                poses.append(pose)
            elif len(target) == 1:
                reasons.setdefault(target[0], []).append((side, reason))
    paper_checks = [_check_paper_goal(goal, components, site) for goal in paper]
    poses.extend(np.array(c.goal.pose) for c in paper_checks if c.reachable)  # the paper's goals compete too
    poses_arr = np.column_stack([np.array(poses, dtype=float).reshape(-1, 3), np.zeros(len(poses))])
    sees, coverage, height_px = _views(poses_arr, components, site)

    # What no level pose frames: each item alone again with the camera tilted (an item no tilted pose serves
    # either keeps its level reason).
    tilted = []
    if camera.tilt_min_deg < 0 or camera.tilt_max_deg > 0:
        for j in np.flatnonzero(~sees.any(axis=0)):
            if j not in flat:
                placed = (_place([side], site, explain=False, tilted=True)[0] for side in sides_of(components[j]))
                tilted += [pose for pose in placed if pose is not None]
    if tilted:
        more = _views(np.array(tilted), components, site)
        poses_arr = np.vstack([poses_arr, tilted])
        sees, coverage, height_px = (np.vstack(pair) for pair in zip((sees, coverage, height_px), more, strict=True))

    # A door or window still without a goal, seen past the side of its own opening (:func:`_beside_jamb`),
    # else in part (:func:`_in_part`).
    finders = []
    if camera.opening_min_coverage < camera.min_coverage:
        finders.append(lambda item: _beside_jamb(item, site, building))
    if camera.partial_min_share > 0:
        finders.append(lambda item: _in_part(item, site))
    for find in finders:
        beside = []
        for j in np.flatnonzero(~sees.any(axis=0)):
            if j not in flat and fills_opening(components[j]):
                found = find(components[j])
                beside += [(j, *found)] if found is not None else []
        if not beside:
            continue
        rows = np.array([pose if len(pose) == 4 else [*pose, 0.0] for _, pose, _, _ in beside])
        more = _views(rows, components, site)
        for row, (j, _, share, height) in enumerate(beside):
            more[0][row, j], more[1][row, j], more[2][row, j] = True, share, height
        poses_arr = np.vstack([poses_arr, rows])
        sees, coverage, height_px = (np.vstack(pair) for pair in zip((sees, coverage, height_px), more, strict=True))

    poses_arr, sees, coverage, height_px, large = _large_enough(
        poses_arr, sees, coverage, height_px, components, site, start
    )
    goals = [
        Goal(
            tuple(float(v) for v in poses_arr[p, :3]),  # type: ignore[arg-type]
            [components[j].guid for j in served],
            {components[j].guid: float(coverage[p, j]) for j in served},
            {components[j].guid: float(height_px[p, j]) for j in served},
            float(poses_arr[p, 3]),
        )
        for p, served in _set_cover(np.where(large.any(axis=0), large, sees), height_px)
    ]
    # The given order: goals by their first item's place in the checklist.
    place = {c.guid: i for i, c in enumerate(components)}
    goals.sort(key=lambda g: min(place[guid] for guid in g.items))
    stops = np.vstack([start, np.array([g.pose[:2] for g in goals]).reshape(-1, 2)])
    radius_m = camera.footprint_radius_m
    lengths = path_lengths(grid, stops, radius_m) if travel == "path" else straight_lengths(stops)
    order = visit_order(lengths)
    unreachable = [
        {"guid": components[j].guid, "reason": LIES_FLAT if j in flat else _reason(components[j], reasons[j], site)}
        for j in range(len(components))
        if not sees[:, j].any()
    ]
    return GoalPlan([goals[k - 1] for k in order], unreachable, _route_length([0, *order], lengths), paper_checks)
