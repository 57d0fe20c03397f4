"""Following a pose route (`app.navigation.lattice.PosePath`) with a differential base: each leg as planned,
turns on the spot, straight legs forward or backing, at the leg's own heading, so the footprint sweeps what
the planner checked; the lidar's points guard every command.

Each control cycle `PoseTracker.command` turns the pose, the velocity, the route, the obstacle points
(building frame) and the goal pose into a velocity command and a status:

- **driving**: on a turn leg, turning on the spot to the leg's end heading at a rate that can stop there; on
  a straight leg, first turning on the spot to the leg's heading when more than `align_rad` off it, then
  driving along the leg's line (forward or backing) steering to a point `lookahead_m` further on the line,
  as fast as it can stop at the leg's end, and no faster than `narrow_speed_mps` plus
  `speed_per_clearance` for each metre the footprint keeps from the nearest point beyond `narrow_clearance_m`
  (up to `cruise_speed_mps`), and no faster than it can brake (at half its limit) to stop `comfortable_m` before
  the nearest point in its way; the steering's rate grows with the speed as pure pursuit's does (2 v / lookahead
  per rad at least), so the line is held over the same distance at any speed. A leg ends when the base is
  within `leg_done_m` of its end (or past it), or within `turn_done_rad` of its heading.
- After the last leg, the **final approach**: along the heading onto the goal point (backing if it is behind),
  then on the spot to the goal's yaw; **reached** once within `position_tolerance_m` and
  `yaw_tolerance_rad`, at rest.
- **replan**: the command's stopping path (a cycle, then braking at the limits) would bring the footprint
  closer to a point than `guard_margin_m` (where it is already closer: closer than the scan's noise explains),
  or the base has made no progress for `stall_s`: it brakes, and the caller plans a new route with what the
  lidar has seen marked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.navigation.lattice import PosePath
from app.navigation.local import Command, DriveLimits, Status, arcs, footprint_clearance_m, wrap_rad


@dataclass(frozen=True)
class TrackerConfig:
    """Tuning of `PoseTracker`; `period_s` is how often `command` is called."""

    period_s: float = 0.1
    cruise_speed_mps: float = 1.3
    narrow_speed_mps: float = 0.25
    narrow_clearance_m: float = 0.0
    comfortable_m: float = 0.05  # kept ahead and beside when braking for a point in the way
    speed_per_clearance: float = 6.0  # m/s per m of clearance beyond narrow_clearance_m
    lookahead_m: float = 0.5
    heading_gain: float = 2.5  # rad/s per rad off the way to the point ahead
    align_rad: float = math.radians(3.0)
    leg_done_m: float = 0.01
    turn_done_rad: float = math.radians(1.0)
    position_tolerance_m: float = 0.05
    yaw_tolerance_rad: float = math.radians(2.0)
    guard_margin_m: float = 0.01
    scan_noise_m: float = 0.03
    stall_s: float = 5.0
    min_progress_m: float = 0.02


class PoseTracker:
    """Follows one pose route at a time; keeps which leg it is on between cycles."""

    def __init__(self, limits: DriveLimits, config: TrackerConfig | None = None) -> None:
        self.limits = limits
        self.config = config or TrackerConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the route (a new one, or a new goal)."""
        self._key: bytes | None = None
        self._leg = 0
        self._best = math.inf
        self._stuck_cycles = 0
        self._points = np.zeros((0, 2))

    @property
    def leg(self) -> int:
        """The leg of the route it is on (= the number of legs done)."""
        return self._leg

    def command(
        self,
        pose_xyyaw: np.ndarray,
        velocity_vw: np.ndarray,
        path: PosePath,
        obstacle_points_xy: np.ndarray | None,
        goal_pose: np.ndarray,
    ) -> Command:
        """This cycle's command. `obstacle_points_xy` (N, 2), building frame; None keeps the last ones."""
        pose = np.asarray(pose_xyyaw, dtype=float)
        velocity = np.asarray(velocity_vw, dtype=float)
        goal = np.asarray(goal_pose, dtype=float)
        key = path.poses.tobytes()
        if key != self._key:
            self.reset()
            self._key = key
        if obstacle_points_xy is not None:
            points = np.asarray(obstacle_points_xy, dtype=float).reshape(-1, 2)
            self._points = points[np.linalg.norm(points - pose[:2], axis=1) < 3.0]
        while self._leg < len(path.kind) and self._leg_done(pose, path):
            self._leg += 1
            self._best, self._stuck_cycles = math.inf, 0
        if self._leg < len(path.kind):
            v, w, remaining = self._follow(pose, velocity, path)
        else:
            v, w, remaining, done = self._final(pose, velocity, goal)
            if done:
                return Command(0.0, 0.0, "reached")
        command = self._limited(velocity, v, w)
        if not self._guarded(pose, command) or self._no_progress(remaining):
            return self._limited(velocity, 0.0, 0.0, "replan")
        return command

    # ---- legs --------------------------------------------------------------------------------------------------
    def _leg_done(self, pose: np.ndarray, path: PosePath) -> bool:
        cfg, k = self.config, self._leg
        a, b = path.poses[k], path.poses[k + 1]
        if path.kind[k] == 0:
            return abs(float(wrap_rad(b[2] - pose[2]))) < cfg.turn_done_rad
        along = (b[:2] - a[:2]) / max(float(np.linalg.norm(b[:2] - a[:2])), 1e-9)
        return float(np.dot(b[:2] - pose[:2], along)) < cfg.leg_done_m

    def _follow(self, pose: np.ndarray, velocity: np.ndarray, path: PosePath) -> tuple[float, float, float]:
        """(v, w) for the present leg, and what is left of it (m, or rad on the spot)."""
        cfg, k = self.config, self._leg
        a, b = path.poses[k], path.poses[k + 1]
        if path.kind[k] == 0:
            error = float(wrap_rad(b[2] - pose[2]))
            return 0.0, self._turn_rate(error), abs(error)
        direction = float(path.kind[k])
        along = (b[:2] - a[:2]) / max(float(np.linalg.norm(b[:2] - a[:2])), 1e-9)
        remaining_m = float(np.dot(b[:2] - pose[:2], along))
        heading_error = float(wrap_rad(a[2] - pose[2]))
        if abs(heading_error) > cfg.align_rad and abs(velocity[0]) < 0.05:
            return 0.0, self._turn_rate(heading_error), remaining_m + abs(heading_error)
        s = float(np.dot(pose[:2] - a[:2], along))
        carrot = a[:2] + along * (s + cfg.lookahead_m)
        bearing = math.atan2(carrot[1] - pose[1], carrot[0] - pose[0]) + (0.0 if direction > 0 else math.pi)
        steer = float(wrap_rad(bearing - pose[2]))
        v = min(
            self._speed_cap(pose, direction), math.sqrt(2 * 0.5 * self.limits.max_accel_mps2 * max(remaining_m, 0.0))
        )
        v = min(v, 2.0 * max(remaining_m, 0.0) + 0.02) * max(math.cos(steer), 0.0) ** 2
        return direction * v, max(cfg.heading_gain, 2.0 * v / cfg.lookahead_m) * steer, remaining_m

    def _final(self, pose: np.ndarray, velocity: np.ndarray, goal: np.ndarray) -> tuple[float, float, float, bool]:
        """(v, w) onto the goal point along the heading, then to the goal's yaw; what is left; whether reached."""
        cfg = self.config
        offset = goal[:2] - pose[:2]
        distance_m = float(np.linalg.norm(offset))
        yaw_error = float(wrap_rad(goal[2] - pose[2]))
        ahead_m = float(np.dot(offset, [math.cos(pose[2]), math.sin(pose[2])]))
        at_rest = abs(velocity[0]) < 0.01 and abs(velocity[1]) < 0.02
        # a goal between cell centres may lie up to half a cell's diagonal beside the route's last pose
        if distance_m < 0.8 * cfg.position_tolerance_m and abs(yaw_error) < 0.75 * cfg.yaw_tolerance_rad:
            return 0.0, 0.0, 0.0, at_rest
        if distance_m > 0.4 * cfg.position_tolerance_m and abs(ahead_m) > 0.01:
            v = math.copysign(min(cfg.narrow_speed_mps, 1.5 * abs(ahead_m)), ahead_m)
            return v, 0.0, distance_m + abs(yaw_error), False
        return 0.0, self._turn_rate(yaw_error), distance_m + abs(yaw_error), False

    def _speed_cap(self, pose: np.ndarray, direction: float) -> float:
        """The speed the clearance allows: `narrow_speed_mps` and more for each metre the footprint keeps from the
        nearest point, and no more than it can brake from (at half the limit) before the nearest point in its
        way, driving in `direction` (+1 forward, -1 backing); at least `narrow_speed_mps`."""
        cfg, lim = self.config, self.limits
        now_m = float(footprint_clearance_m(pose[None], self._points, lim)[0])
        beyond_m = max(now_m - cfg.narrow_clearance_m, 0.0)
        cap = min(cfg.narrow_speed_mps + cfg.speed_per_clearance * beyond_m, cfg.cruise_speed_mps)
        if not len(self._points):
            return cap
        c, s = math.cos(pose[2]), math.sin(pose[2])
        offset = self._points - pose[:2]
        along, across = direction * (offset @ [c, s]), offset @ [-s, c]
        in_way = (along > 0) & (np.abs(across) <= lim.footprint_width_m / 2 + cfg.comfortable_m)
        if not in_way.any():
            return cap
        ahead_m = float(along[in_way].min()) - lim.footprint_length_m / 2 - cfg.comfortable_m
        return min(cap, max(math.sqrt(lim.max_accel_mps2 * max(ahead_m, 0.0)), cfg.narrow_speed_mps))

    def _turn_rate(self, angle_rad: float) -> float:
        """A yaw rate that turns by `angle_rad` and can still stop there at the yaw acceleration limit."""
        lim = self.limits
        w_stop = math.sqrt(2 * 0.75 * lim.max_yaw_accel_radps2 * abs(angle_rad))
        return math.copysign(min(lim.max_yaw_rate_radps, w_stop, 3.0 * abs(angle_rad)), angle_rad)

    # ---- guard and progress --------------------------------------------------------------------------------------
    def _guarded(self, pose: np.ndarray, command: Command) -> bool:
        """Whether the command's stopping path keeps the footprint off the obstacle points (see the module)."""
        cfg, lim = self.config, self.limits
        if len(self._points) == 0 or (command.v_mps == 0.0 and command.w_radps == 0.0):
            return True
        # at the command for a cycle, then braking: as far as at the command for a cycle and half the braking time
        stop_s = cfg.period_s + 0.5 * max(
            abs(command.v_mps) / lim.max_accel_mps2, abs(command.w_radps) / lim.max_yaw_accel_radps2
        )
        t = np.linspace(stop_s / 6, stop_s, 6)
        rollout = arcs(pose, np.array([command.v_mps]), np.array([command.w_radps]), t)[0]
        clearance = footprint_clearance_m(rollout, self._points, lim, signed=True).min()
        now = float(footprint_clearance_m(pose[None], self._points, lim, signed=True)[0])
        return bool(clearance >= min(cfg.guard_margin_m, now - cfg.scan_noise_m))

    def _no_progress(self, remaining: float) -> bool:
        if remaining < self._best - self.config.min_progress_m:
            self._best, self._stuck_cycles = remaining, 0
            return False
        self._stuck_cycles += 1
        return self._stuck_cycles * self.config.period_s > self.config.stall_s

    def _limited(self, velocity: np.ndarray, v: float, w: float, status: Status = "driving") -> Command:
        """(v, w) moved from `velocity` no more than one cycle's accelerations allow."""
        cfg, lim = self.config, self.limits
        dv, dw = lim.max_accel_mps2 * cfg.period_s, lim.max_yaw_accel_radps2 * cfg.period_s
        v = float(np.clip(np.clip(v, -lim.max_speed_mps, lim.max_speed_mps), velocity[0] - dv, velocity[0] + dv))
        w = float(
            np.clip(np.clip(w, -lim.max_yaw_rate_radps, lim.max_yaw_rate_radps), velocity[1] - dw, velocity[1] + dw)
        )
        return Command(v, w, status)
