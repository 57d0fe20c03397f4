"""The robot gateway's Scout side: it drives the Scout 2.0 to goal poses on the storey's map.

A goal ``(x, y, yaw)`` in the building frame becomes a global route (``app.navigation.planner``: A* on
the map inflated by the Scout's half width: whether there is one, and how long), then a route in the
rectangle's pose space (``app.navigation.lattice``: moves along the heading, backing, turns on the spot
where the footprint's sweep is free, with ``lattice_margin_m`` to spare), then a control loop, one cycle
every ``local.period_s`` of simulated time: the pose from wheel odometry corrected by matching the lidar
to the map (:class:`~app.robots.scout.localize.MapLocalizer`), the lidar's returns in the building frame
as the live obstacles (the walls, and what the map lacks), and the pose tracker
(``app.navigation.track``) that drives the route's legs, every command guarded by the returns. A cell
where returns fell in ``unmapped_min_returns`` rings (and more than rays crossed it), away from the map's
walls, is something the map lacks: it goes on this goal's pose space, and when it blocks the rest of the
route, or the tracker is blocked, the route is planned again from where the base stands (blocked twice at
the same pose, it first backs or turns away). Where the pose space holds no route at ``lattice_margin_m``,
it is sought at ``tight_lattice_margin_m``; where neither holds one (or ``pose_routes`` is off), the disc
route is followed by the local controller (``app.navigation.local``: DWA, the final approach, an escape when
it stalls), replanned after an escape on the map with every unmapped cell marked (but those right at the
base, which would block its own start). A goal ends

- ``reached`` once the controller has it within 5 cm and 2 degrees (``ControllerConfig``), at rest;
- ``failed`` with its reason: ``no path: <reason>`` (the planner's: ``goal_in_collision``,
  ``goal_unreachable``, ``outside_map``, ``start_in_collision``; ``goal_unreachable`` also where the disc
  route exists but the rectangle's pose space at the tight margin, on the map alone, holds none: a corner the
  0.93 m base cannot turn, where the local controller only stalled, or touched the walls), ``stalled`` (no
  way on after the controller's escapes and ``max_replans`` new routes, or ``max_pose_replans`` blocked pose routes),
  ``timeout`` (not there after ``timeout_base_s`` plus ``timeout_slack`` times the route at half the top
  speed, turns on the spot at half the top yaw rate included), ``emergency stop``, ``stopped`` (a
  stop command), or ``replaced`` (a newer goal came).

The emergency stop brakes the base to a standstill at once (at the base's own deceleration limit) and
fails the goal; until :meth:`ScoutGateway.reset_emergency_stop` the base is held and new goals are
refused, as the arm's gateway does; its ``.control`` topic reaches this gateway through the same
``workers.gateway.bus.follow_control``. Pause holds the goal: the base brakes and waits, and resume
drives on, on a route planned from where it stands.

Time is counted in control cycles, so the loop behaves the same at any simulated time scale.
"""

from __future__ import annotations

import itertools
import logging
import math
import threading
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

import numpy as np
from scipy import ndimage

from app.core.problems import ConflictError
from app.navigation.costmap import with_points
from app.navigation.footprint import footprint_meets_cells
from app.navigation.grid import OccupancyGrid
from app.navigation.lattice import PoseLattice, PosePath, lattice_for
from app.navigation.local import ControllerConfig, DriveLimits, LocalController, arcs, footprint_clearance_m, wrap_rad
from app.navigation.planner import NoPathError, Path, PlanningMap
from app.navigation.track import PoseTracker, TrackerConfig
from app.robots.scout.drive import SCOUT_2, Pose2D, ScoutBody
from app.robots.scout.lidar import PlanarLidar
from app.robots.scout.localize import MapLocalizer

log = logging.getLogger(__name__)


class ScoutRobot(Protocol):
    """What the gateway needs of a Scout (``sim.scout.SimulatedScout`` provides it)."""

    lidar: PlanarLidar

    def command_velocity(self, linear_m_s: float, angular_rad_s: float) -> None: ...

    def odometry(self) -> Pose2D: ...

    def odometry_velocity(self) -> tuple[float, float]: ...

    def scan(self) -> np.ndarray: ...


class GoalStatus(StrEnum):
    running = "running"
    reached = "reached"
    failed = "failed"


@dataclass(frozen=True)
class ScoutGatewayConfig:
    """``local``: the local controller's tuning, its ``period_s`` the control cycle and its tolerances the
    goal's; ``scan_every``: a lidar ring every this many cycles
    (the RS-LiDAR-16 turns at 10 Hz); ``route_radius_m``: global routes keep the base's centre this far
    from the map's walls (the Scout's half width and a hair: the 0.8 m doors of a flat leave no more),
    and cost more the closer than ``route_clearance_falloff_m`` beyond that they come
    (``route_clearance_weight``): a rectangle 0.93 m long cannot turn into a door on the spot, so the
    route must line up with it a metre before, which the planner's default half-metre falloff does not
    ask; ``timeout_base_s``, ``timeout_slack``: see the module docstring; ``max_replans``: new routes
    after the controller's escapes before the goal fails ``stalled``; ``pose_routes``: plan in the
    footprint's pose space (``lattice_margin_m`` its margin) and follow with ``tracker``, on maps of at
    most ``pose_route_max_cells`` cells (36 heading layers of a storey: a 30 x 30 m floor at 5 cm);
    ``max_pose_replans``: new pose routes after the tracker was blocked before the goal fails ``stalled``
    (those for news from the lidar are not counted); ``unmapped_min_returns``: rings with a return in a cell
    before it counts as an obstacle the map lacks (one stray return does not close a door), each return
    taken ``unmapped_push_m`` beyond where it fell (see :meth:`ScoutGateway._note_unmapped`);
    ``tight_lattice_margin_m``: where the pose space at ``lattice_margin_m`` holds no route, the route is
    sought in the pose space at this margin (the map's 0.75 m doors and passages leave the 0.70 m base
    2.5 cm a side, which the swept rectangle at 2 cm does not pass; at 0 its turns touched walls in the
    simulation), followed with the same guard; None: not; ``escape_s``, ``escape_speed_mps``,
    ``escape_yaw_rate_radps``: where the tracker is blocked again within 5 cm and 3 degrees of where it was
    blocked before (in contact, or a start off the lattice's pose closer to a wall than the margin), the base
    first backs, drives or turns slowly for ``escape_s``, whichever gains most clearance from the lidar's
    points, then plans anew; ``smooth_pose_routes``: the pose route's stretches replaced by single straight
    legs where the swept footprint is free (``PoseLattice.smooth``)."""

    local: ControllerConfig = field(default_factory=ControllerConfig)
    scan_every: int = 1
    route_radius_m: float = SCOUT_2.inscribed_radius_m + 0.01
    route_clearance_weight: float = 10.0
    route_clearance_falloff_m: float = 1.0
    timeout_base_s: float = 30.0
    timeout_slack: float = 3.0
    max_replans: int = 3
    pose_routes: bool = True
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    lattice_margin_m: float = 0.02
    max_pose_replans: int = 12
    unmapped_min_returns: int = 3
    unmapped_push_m: float = 0.03
    tight_lattice_margin_m: float | None = 0.01
    escape_s: float = 1.5
    escape_speed_mps: float = 0.1
    escape_yaw_rate_radps: float = 0.2
    pose_route_max_cells: int = 400_000
    smooth_pose_routes: bool = True

    @property
    def control_period_s(self) -> float:
        return self.local.period_s


@dataclass
class NavigationGoal:
    """One goal and what became of it; times in simulated seconds of the gateway's cycles."""

    id: int
    goal: Pose2D
    status: GoalStatus = GoalStatus.running
    reason: str | None = None
    path: Path | None = None
    pose_path: PosePath | None = None
    replans: int = 0
    started_s: float = 0.0
    finished_s: float | None = None
    deadline_s: float = math.inf


@dataclass
class _Held:
    """Why the base is held still (pause, emergency stop), and whether to plan again when it goes on."""

    paused: bool = False
    estopped: bool = False
    needs_replan: bool = False


class ScoutGateway:
    """Drives one Scout on ``grid`` (its storey's map, building frame), starting at ``start``; call
    :meth:`tick` once per control cycle (or :meth:`run_goal` to drive headless). Thread-safe."""

    def __init__(
        self,
        robot: ScoutRobot,
        grid: OccupancyGrid,
        start: Pose2D,
        config: ScoutGatewayConfig | None = None,
        body: ScoutBody = SCOUT_2,
    ) -> None:
        self.robot = robot
        self.config = config or ScoutGatewayConfig()
        self.body = body
        self.grid = grid
        self.planning_map = self._planning_map(grid)
        self.localizer = MapLocalizer(grid, start)
        self.local = LocalController(drive_limits(body), self.config.local)
        self.tracker = PoseTracker(drive_limits(body), self.config.tracker)
        self.lattice = (
            self._lattice(self.config.lattice_margin_m)
            if self.config.pose_routes and grid.occupied.size <= self.config.pose_route_max_cells
            else None
        )
        self._tight: PoseLattice | None = None  # the pose space at the tight margin, once it was needed
        self._route_lattice = self.lattice  # the one the pose route in progress was planned on
        self._fresh = np.zeros((0, 2), dtype=np.int64)  # unmapped cells not yet on the lattice
        self._points_building: np.ndarray = np.zeros((0, 2))  # the latest ring's returns
        # cells where a return fell this goal, away from the map's own walls (returns off a wall's face
        # land in its cell or the next, noise included): what the map lacks
        self._unmapped = np.zeros(grid.shape, dtype=bool)
        self._returns = np.zeros(grid.shape, dtype=np.int32)  # rings with a return in the cell, this goal
        self._crossings = np.zeros(grid.shape, dtype=np.int32)  # rings with a ray crossing it just before its return
        self._walls = ndimage.binary_dilation(grid.occupied, iterations=2)
        self.pose = self.localizer.pose
        self.ranges: np.ndarray | None = None  # the latest lidar ring (ray 0 ahead: the frontal range D)
        self.time_s = 0.0
        self.cycles = 0
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._goals: dict[int, NavigationGoal] = {}
        self._active: NavigationGoal | None = None
        self._held = _Held()
        self._blocked_at: Pose2D | None = None  # where the tracker was last blocked, this goal
        self._escape: tuple[float, float, int] | None = None  # the escape move (v, w) and its cycles left

    # ---- commands ---------------------------------------------------------------------------------
    def navigate(self, goal: Pose2D) -> int:
        """Start driving to ``goal`` (building frame); its id. A goal without a route fails at once with
        the planner's reason; during an emergency stop a goal is refused (``ConflictError``)."""
        with self._lock:
            if self._held.estopped:
                raise ConflictError("emergency stop is active")
            target = NavigationGoal(next(self._ids), Pose2D(*map(float, goal)), started_s=self.time_s)
            if self._active is not None:
                self._finish(self._active, GoalStatus.failed, "replaced")
            self._goals[target.id] = target
            self._active = target
            self._unmapped[:] = False
            self._returns[:] = 0
            self._crossings[:] = 0
            self.local.reset()
            self.tracker.reset()
            if self.lattice is not None:  # this goal's obstacles on a fresh copy
                self.lattice = self._route_lattice = self._lattice(self.config.lattice_margin_m)
                self._tight = None
            self._fresh = np.zeros((0, 2), dtype=np.int64)
            self._blocked_at, self._escape = None, None
            self._plan(target)
            return target.id

    def status(self, goal_id: int) -> NavigationGoal:
        """The goal ``goal_id`` (``KeyError`` for an id this gateway never issued)."""
        with self._lock:
            return self._goals[goal_id]

    def stop(self) -> None:
        """Brake and drop the goal in progress (it fails ``stopped``); new goals are welcome."""
        with self._lock:
            if self._active is not None:
                self._finish(self._active, GoalStatus.failed, "stopped")
            self.robot.command_velocity(0.0, 0.0)

    def emergency_stop(self) -> None:
        """Brake to a standstill now and hold; the goal in progress fails (``emergency stop``)."""
        with self._lock:
            self._held.estopped = True
            if self._active is not None:
                self._finish(self._active, GoalStatus.failed, "emergency stop")
            self.robot.command_velocity(0.0, 0.0)

    @property
    def estopped(self) -> bool:
        with self._lock:
            return self._held.estopped

    def reset_emergency_stop(self) -> None:
        """Accept goals again (nothing starts by itself)."""
        with self._lock:
            self._held.estopped = False

    def pause(self) -> None:
        """Brake and hold the goal in progress until :meth:`resume`."""
        with self._lock:
            self._held.paused = True
            self.robot.command_velocity(0.0, 0.0)

    def resume(self) -> None:
        """Drive on to the held goal, on a route planned from where the base now stands."""
        with self._lock:
            self._held.paused = False
            self._held.needs_replan = True

    # ---- the control loop ---------------------------------------------------------------------------
    def tick(self) -> None:
        """One control cycle: localise, then command the base toward the active goal (or hold it)."""
        with self._lock:
            self._cycle()

    def run_goal(self, goal: Pose2D, advance) -> NavigationGoal:
        """Drive to ``goal`` headless: a cycle, then ``advance(control_period_s)`` of simulated time, until
        the goal is reached or failed."""
        goal_id = self.navigate(goal)
        while self.status(goal_id).status is GoalStatus.running:
            self.tick()
            advance(self.config.control_period_s)
        return self.status(goal_id)

    def _cycle(self) -> None:
        cfg = self.config
        points_base = None
        if self.cycles % cfg.scan_every == 0:
            self.ranges = self.robot.scan()
            points_base = self.robot.lidar.points_xy(Pose2D(0.0, 0.0, 0.0), self.ranges)
        self.pose = self.localizer.update(self.robot.odometry(), points_base)
        if points_base is not None:
            self._points_building = points_base @ _rotation(self.pose.yaw_rad).T + np.array(self.pose[:2])
            if self._active is not None:
                self._note_unmapped(self.ranges)
        self.cycles += 1
        self.time_s = self.cycles * cfg.control_period_s
        goal = self._active
        if goal is None or self._held.estopped or self._held.paused:
            self.robot.command_velocity(0.0, 0.0)
            return
        if self._held.needs_replan:
            self._held.needs_replan = False
            self._plan(goal)
        if goal.status is GoalStatus.running and self.time_s > goal.deadline_s:
            self._finish(goal, GoalStatus.failed, "timeout")
        if goal.status is not GoalStatus.running:
            self.robot.command_velocity(0.0, 0.0)
            return
        if goal.pose_path is not None:
            self._track(goal, points_base is not None)
            return
        assert goal.path is not None
        command = self.local.command(
            np.array(self.pose),
            np.array(self.robot.odometry_velocity()),
            goal.path.points_xy,
            None if points_base is None else self._points_building,
            np.array(goal.goal),
        )
        if command.status == "reached":
            self._finish(goal, GoalStatus.reached, None)
        elif command.status == "stalled":
            self._finish(goal, GoalStatus.failed, "stalled")
        elif command.status == "replan":
            goal.replans += 1
            if goal.replans > cfg.max_replans:
                self._finish(goal, GoalStatus.failed, "stalled")
            else:
                self._plan(goal, with_live_obstacles=True)
        self.robot.command_velocity(command.v_mps, command.w_radps)

    def _note_unmapped(self, ranges: np.ndarray) -> None:
        """Count the ring's returns per cell away from the map's walls, and the cells its rays crossed just
        before their return; a cell with returns in ``unmapped_min_returns`` rings, and in more rings than
        rays crossed it, is something the map lacks. Each return is taken ``unmapped_push_m`` beyond where it
        fell: a face on a cell's edge (a pallet's, exactly so in the simulation) otherwise sends half its
        returns into the free cell in front, which then closes a passage the rectangle fits through; with
        the push most go into the face's own cell, and the cell in front is crossed more often than hit.
        The ranges are taken raw: median-filtered over neighbouring rays, a grazing ray past a wall's end
        takes a farther neighbour's range, a phantom return up to 15 cm off the wall that closed a passage
        (the driving bench's duplex drive 1)."""
        cfg, lidar = self.config, self.robot.lidar
        rotation, here = _rotation(self.pose.yaw_rad), np.array(self.pose[:2])
        origin = Pose2D(0.0, 0.0, 0.0)
        hits = self._cells_away_from_walls(lidar.points_xy(origin, ranges + cfg.unmapped_push_m) @ rotation.T + here)
        crossed = lidar.points_xy(origin, ranges + cfg.unmapped_push_m - self.grid.resolution_m)
        crossed = self._cells_away_from_walls(crossed @ rotation.T + here)
        self._returns[hits[:, 0], hits[:, 1]] += 1
        self._crossings[crossed[:, 0], crossed[:, 1]] += 1
        returns = self._returns[hits[:, 0], hits[:, 1]]
        seen = (returns >= cfg.unmapped_min_returns) & (returns > self._crossings[hits[:, 0], hits[:, 1]])
        new = hits[seen & ~self._unmapped[hits[:, 0], hits[:, 1]]]
        self._unmapped[new[:, 0], new[:, 1]] = True
        self._fresh = np.concatenate([self._fresh, new])

    def _cells_away_from_walls(self, points_xy: np.ndarray) -> np.ndarray:
        """The distinct cells (N, 2) of ``points_xy`` on the map and away from its walls."""
        cells = self.grid.cell_of(points_xy)
        cells = cells[self.grid.inside(cells)]
        return np.unique(cells[~self._walls[cells[:, 0], cells[:, 1]]], axis=0).reshape(-1, 2)

    def _track(self, goal: NavigationGoal, scanned: bool) -> None:
        """A cycle on the pose route: a new route when what the lidar has seen newly blocks the rest of this
        one, or the tracker is blocked; the goal fails ``stalled`` after ``max_pose_replans`` new routes."""
        assert goal.pose_path is not None
        if self._escape is not None:
            self._escape_cycle(goal)
            return
        marked = len(self._fresh) and self._mark_fresh()
        if marked and not self._route_lattice.still_free(goal.pose_path, self.tracker.leg):
            self._replan_pose(goal, counted=False)  # news, not a failure
            if goal.status is not GoalStatus.running or goal.pose_path is None:
                self.robot.command_velocity(0.0, 0.0)
                return
        command = self.tracker.command(
            np.array(self.pose),
            np.array(self.robot.odometry_velocity()),
            goal.pose_path,
            self._points_building if scanned else None,
            np.array(goal.goal),
        )
        if command.status == "reached":
            self._finish(goal, GoalStatus.reached, None)
        elif command.status == "replan":
            self._mark_fresh()
            moved_m, turned_rad = _moved(self._blocked_at or Pose2D(math.inf, math.inf, 0.0), self.pose)
            stuck = moved_m < 0.05 and turned_rad < math.radians(3)
            self._blocked_at = self.pose
            escape = self._escape_move() if stuck else None
            if escape is not None:  # blocked again where it was blocked before: back off first, then a new route
                self._escape = (*escape, round(self.config.escape_s / self.config.control_period_s))
            else:
                self._replan_pose(goal)
        self.robot.command_velocity(command.v_mps, command.w_radps)

    def _escape_move(self) -> tuple[float, float] | None:
        """The slow move (backing, forward, turning either way, backing while turning) whose footprint over
        ``escape_s`` gains most clearance from the lidar's points, if one gains any."""
        cfg, limits = self.config, drive_limits(self.body)
        v, w = cfg.escape_speed_mps, cfg.escape_yaw_rate_radps
        moves = np.array([(-v, 0.0), (v, 0.0), (0.0, w), (0.0, -w), (-v, w), (-v, -w)])
        pose, points = np.array(self.pose), self._points_building
        if not len(points):
            return None
        points = points[np.linalg.norm(points - pose[:2], axis=1) < 3.0]
        rollout = arcs(pose, moves[:, 0], moves[:, 1], np.linspace(0.1, cfg.escape_s, 10))
        gained = footprint_clearance_m(rollout, points, limits, signed=True).min(axis=1)
        gained -= footprint_clearance_m(pose[None], points, limits, signed=True)[0]
        best = int(np.argmax(gained))
        return (float(moves[best, 0]), float(moves[best, 1])) if gained[best] > 0.005 else None

    def _escape_cycle(self, goal: NavigationGoal) -> None:
        """A cycle of the escape move; when it is done, a new route (counted) from where the base is."""
        assert self._escape is not None
        v, w, cycles = self._escape
        if cycles <= 0:
            self._escape = None
            self.robot.command_velocity(0.0, 0.0)
            self._replan_pose(goal)
            return
        self._escape = (v, w, cycles - 1)
        self.robot.command_velocity(v, w)

    def _mark_fresh(self) -> bool:
        """Put the unmapped cells seen since the last time on the lattice, but those the base's own footprint
        (grown by the lattice's margin and a little) covers: a return there is noise, or a contact the lattice
        cannot plan out of. Whether any went on."""
        assert self.lattice is not None
        pose = self.pose
        offsets = self.grid.centre_of(self._fresh) - np.array(pose[:2])
        grow_m = 2 * (self.config.lattice_margin_m + 0.02)
        own = footprint_meets_cells(
            offsets, pose.yaw_rad, self.body.length_m + grow_m, self.body.width_m + grow_m, self.grid.resolution_m / 2
        )
        cells, self._fresh = self._fresh[~own], self._fresh[own]  # those under the base: when it has left
        self.lattice.update(cells)
        if self._tight is not None:
            self._tight.update(cells)
        return bool(len(cells))

    def _replan_pose(self, goal: NavigationGoal, *, counted: bool = True) -> None:
        goal.replans += counted
        if goal.replans > self.config.max_pose_replans:
            self._finish(goal, GoalStatus.failed, "stalled")
            return
        self._plan_pose(goal)
        if goal.pose_path is None:  # none with what the lidar saw: the disc route and the local controller try
            self.local.reset()
            self._plan(goal, with_live_obstacles=True)

    def _plan_pose(self, goal: NavigationGoal) -> None:
        """The pose route from the present pose, at the lattice's margin, else at the tight margin (None when
        neither holds one: the disc route is followed)."""
        assert self.lattice is not None
        self.tracker.reset()
        # a search bound: the disc route's length four times over, and ten metres for turns and detours
        limit_m = 10.0 + 4.0 * (
            goal.path.length_m if goal.path is not None else math.dist(self.pose[:2], goal.goal[:2])
        )
        pose, target = np.array(self.pose), np.array(goal.goal)
        self._route_lattice = self.lattice
        goal.pose_path = self.lattice.plan(pose, target, limit_m=limit_m)
        margin_m = self.config.tight_lattice_margin_m
        if goal.pose_path is None and margin_m is not None:
            if self._tight is None:  # with what the lidar marked so far
                self._tight = self._lattice(margin_m)
                self._tight.update(np.argwhere(self.lattice.occupied & ~self.grid.occupied))
            self._route_lattice = self._tight
            goal.pose_path = self._tight.plan(pose, target, limit_m=limit_m)
        if goal.pose_path is not None and self.config.smooth_pose_routes:
            goal.pose_path = self._route_lattice.smooth(goal.pose_path, pose)
        if goal.pose_path is not None:
            body, cfg = self.body, self.config
            drive_s = goal.pose_path.length_m / (0.5 * body.max_linear_speed_m_s)
            turn_s = goal.pose_path.turn_rad / (0.5 * body.max_angular_speed_rad_s)
            goal.deadline_s = self.time_s + cfg.timeout_base_s + cfg.timeout_slack * (drive_s + turn_s)

    def _lattice(self, margin_m: float) -> PoseLattice:
        """This map's pose space for the base at ``margin_m``, a copy of its own (for this goal's marks)."""
        return lattice_for(self.grid, self.body.length_m, self.body.width_m, margin_m=margin_m)

    # ---- goals ------------------------------------------------------------------------------------------
    def _plan(self, goal: NavigationGoal, with_live_obstacles: bool = False) -> None:
        """A route from the present pose (on the map with the lidar's returns marked, after an escape);
        a goal without one fails with the planner's reason."""
        planning_map = self.planning_map
        unmapped_xy = self.grid.centre_of(np.argwhere(self._unmapped))
        if with_live_obstacles and len(unmapped_xy):
            # what the lidar has seen that the map lacks, less what is right at the base (else the start is
            # blocked)
            away = np.linalg.norm(unmapped_xy - np.array(self.pose[:2]), axis=1) > self.config.route_radius_m + 0.1
            planning_map = self._planning_map(with_points(self.grid, unmapped_xy[away]))
        try:
            goal.path = planning_map.plan(
                np.array(self.pose[:2]),
                np.array(goal.goal[:2]),
                start_tolerance_m=self.config.route_radius_m if with_live_obstacles else 0.0,
            )
        except NoPathError as exc:
            if with_live_obstacles:  # what blocks it may be gone by now: the controller tries on
                return
            self._finish(goal, GoalStatus.failed, f"no path: {exc.reason}")
            return
        cfg = self.config
        route_s = goal.path.length_m / (0.5 * self.body.max_linear_speed_m_s)
        goal.deadline_s = self.time_s + cfg.timeout_base_s + cfg.timeout_slack * route_s
        if self.lattice is not None and not with_live_obstacles:
            self._plan_pose(goal)
            tight = self._tight
            unmarked = tight is not None and not (tight.occupied & ~self.grid.occupied).any()
            if goal.pose_path is None and unmarked and tight.leaves(np.array(self.pose)):
                # the map alone holds no way there for the base's rectangle: the local controller would stall
                self._finish(goal, GoalStatus.failed, "no path: goal_unreachable")

    def _planning_map(self, grid: OccupancyGrid) -> PlanningMap:
        cfg = self.config
        return PlanningMap(
            grid,
            robot_radius_m=cfg.route_radius_m,
            clearance_weight=cfg.route_clearance_weight,
            clearance_falloff_m=cfg.route_clearance_falloff_m,
        )

    def _finish(self, goal: NavigationGoal, status: GoalStatus, reason: str | None) -> None:
        goal.status, goal.reason, goal.finished_s = status, reason, self.time_s
        if self._active is goal:
            self._active = None
            self.local.reset()
        if reason is not None:
            log.info("goal %s %s: %s", goal.id, status, reason)


def drive_limits(body: ScoutBody) -> DriveLimits:
    """The local controller's view of the base: its speed and acceleration limits and its footprint."""
    return DriveLimits(
        max_speed_mps=body.max_linear_speed_m_s,
        max_yaw_rate_radps=body.max_angular_speed_rad_s,
        max_accel_mps2=body.max_linear_accel_m_s2,
        max_yaw_accel_radps2=body.max_angular_accel_rad_s2,
        footprint_length_m=body.length_m,
        footprint_width_m=body.width_m,
    )


def _moved(before: Pose2D, after: Pose2D) -> tuple[float, float]:
    """How far (m) and how much (rad) the base moved between two poses."""
    return math.dist(before[:2], after[:2]), abs(float(wrap_rad(after.yaw_rad - before.yaw_rad)))


def _rotation(yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])
