"""The simulated Scout 2.0 on a storey: true pose, its drive, wheel odometry that drifts, lidar, PTZ camera.

:class:`SimulatedScout` is the robot as the gateway meets it: it takes velocity commands, reports wheel
odometry and lidar scans, and nothing else. Inside it keeps the truth the simulation measures against:

- the true pose in the ``building`` frame, moved by :meth:`SimulatedScout.advance` in ``physics_dt_s``
  steps, each reaching for the commanded velocity within the acceleration limits
  (:meth:`ScoutBody.accelerate`) and integrated exactly along the arc; the simulation's
  :class:`~sim.world.SimClock` advances with it (the Scout is the time master of its simulation, as the
  KUKA controller is of the assembly's);
- the world it drives in: an occupancy grid of what really stands there (the BIM map plus what the map
  lacks, such as a pallet). The robot never drives into it: a step whose footprint would meet an
  occupied cell is not taken, the base stops and the contact is counted (a bumper);
- wheel odometry: the wheels' speeds as their encoders read them, each pair off by a scale error, the
  base turning on a slip track that is not the nominal one (each drawn once per robot from ``seed``),
  plus white noise per reading, integrated with the nominal model: it starts at the true pose (the
  robot is told where it starts) and drifts from there;
- the lidar ring (:class:`~app.robots.scout.lidar.PlanarLidar`) cast from the true pose into the world,
  with seeded range noise; the PTZ camera's pose (:class:`~app.robots.scout.ptz.PtzMount`) for the
  renderer.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np

from app.navigation.grid import OccupancyGrid
from app.robots.scout.drive import SCOUT_2, Pose2D, ScoutBody, T_from_pose, integrate_arc
from app.robots.scout.lidar import PlanarLidar, RayCaster
from app.robots.scout.ptz import PtzMount
from sim.world import SimClock


@dataclass(frozen=True)
class OdometryErrors:
    """How wrong the wheel odometry is: ``wheel_scale_sigma`` (each side's wheel radius, relative),
    ``track_scale_sigma`` (the slip track, relative), both drawn once per robot, and
    ``wheel_speed_sigma_m_s`` (white noise on every encoder reading)."""

    wheel_scale_sigma: float = 0.002
    track_scale_sigma: float = 0.005
    wheel_speed_sigma_m_s: float = 0.003


@dataclass
class DriveTruth:
    """What the simulation measured of the drive: distance along the true path, the least clearance
    between the footprint and the world, and the contacts the bumper stopped."""

    distance_m: float = 0.0
    min_clearance_m: float = math.inf
    contacts: int = 0


class SimulatedScout:
    """One simulated Scout 2.0 in ``world`` (what really stands on the storey), starting at ``start``
    (building frame); thread-safe."""

    def __init__(
        self,
        world: OccupancyGrid,
        start: Pose2D,
        clock: SimClock | None = None,
        body: ScoutBody = SCOUT_2,
        lidar: PlanarLidar | None = None,
        ptz: PtzMount | None = None,
        odometry_errors: OdometryErrors | None = None,
        seed: int = 0,
        physics_dt_s: float = 0.01,
    ) -> None:
        self.world = world
        self.body = body
        self.lidar = lidar or PlanarLidar()
        self.ptz = ptz or PtzMount()
        self.clock = clock or SimClock(scale=1e9)  # headless: as fast as the host goes
        self.physics_dt_s = physics_dt_s
        self.truth = DriveTruth()
        self._caster = RayCaster(world)
        self._rng = np.random.default_rng(seed)
        errors = odometry_errors or OdometryErrors()
        self._wheel_scale = 1.0 + self._rng.normal(0.0, errors.wheel_scale_sigma, 2)  # left, right
        self._true_track_m = body.effective_track_m * (1.0 + self._rng.normal(0.0, errors.track_scale_sigma))
        self._wheel_speed_sigma_m_s = errors.wheel_speed_sigma_m_s
        self._lock = threading.Lock()
        self._pose = Pose2D(*map(float, start))
        self._odometry = self._pose
        self._velocity = (0.0, 0.0)
        self._odometry_velocity = (0.0, 0.0)
        self._command = (0.0, 0.0)
        self.pan_rad = 0.0
        self.tilt_rad = 0.0
        if self._footprint_clearance_m(self._pose) <= 0.0:
            raise ValueError(f"the Scout cannot start at {tuple(round(v, 3) for v in start)}: it stands in an obstacle")
        self.truth.min_clearance_m = self._footprint_clearance_m(self._pose)

    # ---- what the gateway sees ----------------------------------------------------------------------
    def command_velocity(self, linear_m_s: float, angular_rad_s: float) -> None:
        """The velocity the base drives toward from now on (clamped to its speed limits)."""
        with self._lock:
            self._command = self.body.clamp(linear_m_s, angular_rad_s)

    def odometry(self) -> Pose2D:
        """Where the wheel odometry says the base is (building frame, drifting)."""
        with self._lock:
            return self._odometry

    def odometry_velocity(self) -> tuple[float, float]:
        """The base's ``(v_m_s, w_rad_s)`` as the encoders read it."""
        with self._lock:
            return self._odometry_velocity

    def scan(self) -> np.ndarray:
        """One lidar ring from where the robot really is (ranges in metres, ``inf``: no return)."""
        with self._lock:
            pose = self._pose
        return self.lidar.scan(self._caster, pose, self._rng)

    # ---- the truth ------------------------------------------------------------------------------------
    @property
    def pose(self) -> Pose2D:
        """The true pose in the building frame."""
        with self._lock:
            return self._pose

    @property
    def velocity(self) -> tuple[float, float]:
        """The true ``(v_m_s, w_rad_s)``."""
        with self._lock:
            return self._velocity

    def T_building_base(self) -> np.ndarray:
        return T_from_pose(self.pose)

    def T_building_camera(self) -> np.ndarray:
        """The PTZ camera's optical frame in the building frame, at the present pan and tilt."""
        return self.T_building_base() @ self.ptz.T_base_camera(self.pan_rad, self.tilt_rad)

    # ---- simulated time ---------------------------------------------------------------------------------
    def advance(self, duration_s: float) -> None:
        """Drive on for ``duration_s`` simulated seconds (physics steps, the last one shorter when it does not
        divide), advancing the clock."""
        whole = math.floor(duration_s / self.physics_dt_s + 1e-9)
        rest_s = duration_s - whole * self.physics_dt_s
        for dt_s in [self.physics_dt_s] * whole + ([rest_s] if rest_s > 1e-12 else []):
            with self._lock:
                self._step(dt_s)
            self.clock.advance_to(self.clock.now_s() + dt_s)

    def _step(self, dt_s: float) -> None:
        v, w = self.body.accelerate(self._velocity, self._command, dt_s)
        moved = integrate_arc(self._pose, v, w, dt_s)
        clearance_m = self._footprint_clearance_m(moved)
        if clearance_m <= 0.0:  # the bumper: the base stops short of the contact
            self.truth.contacts += 1
            v, w = 0.0, 0.0
        else:
            self.truth.distance_m += math.hypot(moved.x_m - self._pose.x_m, moved.y_m - self._pose.y_m)
            self.truth.min_clearance_m = min(self.truth.min_clearance_m, clearance_m)
            self._pose = moved
        self._velocity = (v, w)
        # the encoders: each side's true surface speed on the true slip track, read with its scale and noise
        half = w * self._true_track_m / 2.0
        read = self._wheel_scale * np.array([v - half, v + half])
        read = read + self._rng.normal(0.0, self._wheel_speed_sigma_m_s, 2)
        self._odometry_velocity = self.body.body_velocity(float(read[0]), float(read[1]))
        self._odometry = integrate_arc(self._odometry, *self._odometry_velocity, dt_s)

    def _footprint_clearance_m(self, pose: Pose2D) -> float:
        """Least distance from the footprint's outline to what stands in the world (within a cell; 0: contact)."""
        ij = self.world.cell_of(np.array(pose[:2]))
        if self.world.inside(ij):
            centre_m = self._caster.clearance_m[ij[0], ij[1]] - self.world.resolution_m
            if centre_m > self.body.circumscribed_radius_m + 0.25:  # far from everything: no outline needed
                return float(centre_m - self.body.circumscribed_radius_m)
        per_side = math.ceil(self.body.length_m / self.world.resolution_m)
        ij = self.world.cell_of(self.body.footprint_xy(pose, per_side))
        if not self.world.inside(ij).all():
            return 0.0  # off the map: treated as a wall
        clearance = self._caster.clearance_m[ij[:, 0], ij[:, 1]]
        return 0.0 if (clearance == 0.0).any() else float(clearance.min() - self.world.resolution_m / 2.0)


@dataclass
class Box:
    """An obstacle the map lacks (a pallet): an axis-aligned box centred at ``x_m``, ``y_m`` in the
    building frame, ``width_m`` along x, ``depth_m`` along y."""

    x_m: float
    y_m: float
    width_m: float
    depth_m: float
    name: str = field(default="obstacle")


def with_boxes(grid: OccupancyGrid, boxes: list[Box]) -> OccupancyGrid:
    """A copy of ``grid`` with every cell that a box covers (any part of it) marked occupied."""
    occupied = grid.occupied.copy()
    for box in boxes:
        low = grid.cell_of(np.array([box.x_m - box.width_m / 2.0, box.y_m - box.depth_m / 2.0]))
        high = grid.cell_of(np.array([box.x_m + box.width_m / 2.0, box.y_m + box.depth_m / 2.0]))
        rows, cols = grid.shape
        i0, j0 = np.clip(low, 0, [rows, cols])
        i1, j1 = np.clip(high + 1, 0, [rows, cols])
        occupied[i0:i1, j0:j1] = True
    return OccupancyGrid(occupied, grid.resolution_m, grid.origin_xy)
