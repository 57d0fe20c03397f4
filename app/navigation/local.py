"""Local control of a differential (skid-steer) base along a global route, around obstacles the map lacks.

Each control cycle `LocalController.command` turns the robot's pose and velocity, the global route, the
live obstacle points (lidar hits in the building frame: walls, and whatever the map lacks) and the goal
pose into a velocity command and a status:

- **driving**: a Dynamic Window Approach (Fox et al. 1997). The (v, w) reachable within one cycle at the
  acceleration limits are sampled on a grid, each is rolled out as a circular arc over `horizon_s`, arcs
  whose rectangular footprint comes closer than `safety_margin_m` to an obstacle point before the robot
  could have stopped on them (one cycle, then braking at the limits) are dropped (where it already is
  closer, as in a narrow door: those getting closer than the scan's noise explains, or than
  `contact_margin_m`; the scan's ranges median-filtered first), and the rest are scored
  by how far along the route the arc's end gets, how far off the route it is, how far its heading is from
  the way to a carrot `lookahead_m` further on the route (or the sharp corner before it, which is driven to
  and turned at on the spot until the carrot is within `aligned_rad`: a long base must enter a door
  straight), and the arc's clearance over the whole horizon. Speeds are capped so the robot can stop at the
  goal, and so it can brake to `narrow_speed_mps` before an arc's footprint comes within `comfortable_m` of a
  point. Where the route goes on behind the base and it cannot turn round (a passage narrower than its turning
  circle), it backs along the route. All arcs and points are evaluated at once in NumPy.
- Near the goal (`approach_m`) a **final approach** faces the goal point, drives onto it (backing onto it
  when it overshot) and turns in place to the goal's yaw; **reached** once within `position_tolerance_m`
  and `yaw_tolerance_rad`, at rest.
- **Escape** when it stalls (no admissible arc, or no progress along the route for `stall_s`): turn in
  place toward the carrot if that is clear, else back off turning toward it, else straight back, for
  `escape_s`; then **replan** once (the caller plans a new route, best with the live obstacles marked:
  `app.navigation.costmap.with_points`). After `max_escapes` escapes without progress it reports **stalled**
  and holds still.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import ndimage

Status = Literal["driving", "reached", "stalled", "replan"]


@dataclass(frozen=True)
class DriveLimits:
    """A differential base's limits and its rectangular footprint, centred on the base frame (x forward); a
    robot's model gives them (the Scout's: `app.robots.scout.gateway.drive_limits`)."""

    max_speed_mps: float
    max_yaw_rate_radps: float
    max_accel_mps2: float
    max_yaw_accel_radps2: float
    footprint_length_m: float
    footprint_width_m: float

    @property
    def circumscribed_radius_m(self) -> float:
        return math.hypot(self.footprint_length_m, self.footprint_width_m) / 2


@dataclass(frozen=True)
class ControllerConfig:
    """Tuning of `LocalController`; `period_s` is how often `command` is called."""

    period_s: float = 0.1
    horizon_s: float = 2.0
    rollout_steps: int = 20
    speed_samples: int = 6
    yaw_rate_samples: int = 13
    safety_margin_m: float = 0.05  # least distance from the footprint to an obstacle point on an arc
    scan_noise_m: float = 0.03  # how much closer than its surface a noisy point may lie (the lidar's 2 cm sigma)
    median_rays: int = 5  # the scan's ranges median-filtered over this many neighbouring rays (1: raw)
    contact_margin_m: float = 0.05  # closer than the safety margin (a narrow door), never closer than this
    narrow_speed_mps: float = 0.3  # the top speed with the footprint closer than `comfortable_m` to a point
    comfortable_m: float = 0.2  # clearance below which arcs are penalised
    lookahead_m: float = 0.6
    approach_m: float = 0.5
    turn_in_place_rad: float = math.radians(30)  # the carrot this far off the heading: turn in place first
    aligned_rad: float = math.radians(4)  # ... until it is this close (a long base must enter a door straight)
    approach_speed_mps: float = 0.3
    position_tolerance_m: float = 0.05
    yaw_tolerance_rad: float = math.radians(2.0)
    stall_s: float = 3.0
    min_progress_m: float = 0.1
    escape_s: float = 2.0
    escape_speed_mps: float = 0.2
    max_escapes: int = 3
    weight_progress: float = 1.0  # per metre along the route
    weight_path: float = 5.0  # per metre off the route (the worst along the arc)
    weight_heading: float = 0.3  # per radian off the way to the carrot
    weight_clearance: float = 1.0  # per metre of clearance below comfortable_m


@dataclass(frozen=True)
class Command:
    v_mps: float
    w_radps: float
    status: Status


def wrap_rad(angle: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) folded into [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def arcs(pose_xyyaw: np.ndarray, v: np.ndarray, w: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Poses (S, T, 3) after times `t` (T,) at constant (v, w) (S,) from `pose_xyyaw`: exact circular arcs."""
    x, y, yaw = pose_xyyaw
    v, w = v[:, None], w[:, None]
    heading = yaw + w * t
    straight = np.abs(w) < 1e-9
    w_safe = np.where(straight, 1.0, w)
    dx = np.where(straight, v * t * np.cos(yaw), v / w_safe * (np.sin(heading) - np.sin(yaw)))
    dy = np.where(straight, v * t * np.sin(yaw), -v / w_safe * (np.cos(heading) - np.cos(yaw)))
    return np.stack([x + dx, y + dy, heading], axis=-1)


def footprint_clearance_m(
    poses: np.ndarray, points_xy: np.ndarray, limits: DriveLimits, *, signed: bool = False
) -> np.ndarray:
    """Distance (..., ) from the footprint at each pose (..., 3) to the nearest of `points_xy` (N, 2); 0 inside,
    or, `signed`, minus the depth of the deepest point inside (so "no closer" still means something there)."""
    if len(points_xy) == 0:
        return np.full(poses.shape[:-1], np.inf)
    # float32 and no (..., N, 2) temporaries: this is the controller's inner loop (arcs x times x points)
    points = np.asarray(points_xy, dtype=np.float32)
    dx = points[:, 0] - poses[..., 0, None].astype(np.float32)
    dy = points[:, 1] - poses[..., 1, None].astype(np.float32)
    c = np.cos(poses[..., 2, None]).astype(np.float32)
    s = np.sin(poses[..., 2, None]).astype(np.float32)
    along = np.abs(c * dx + s * dy) - np.float32(limits.footprint_length_m / 2)
    across = np.abs(c * dy - s * dx) - np.float32(limits.footprint_width_m / 2)
    if signed:
        depth = np.minimum(np.maximum(along, across), 0.0)
        along, across = np.maximum(along, 0.0), np.maximum(across, 0.0)
        return (np.sqrt(along * along + across * across) + depth).min(axis=-1).astype(float)
    along, across = np.maximum(along, 0.0), np.maximum(across, 0.0)
    return np.sqrt((along * along + across * across).min(axis=-1)).astype(float)


class Route:
    """The global route as a polyline with arc lengths: projection, carrot, distance to it."""

    def __init__(self, path_xy: np.ndarray) -> None:
        self.points = np.asarray(path_xy, dtype=float)
        if len(self.points) == 1:
            self.points = np.repeat(self.points, 2, axis=0)
        self.starts, self.ends = self.points[:-1], self.points[1:]
        self.seg_len = np.linalg.norm(self.ends - self.starts, axis=1)
        self.s_at = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.length_m = float(self.s_at[-1])

    def nearest(self, xy: np.ndarray, s_from: float, s_to: float) -> tuple[np.ndarray, np.ndarray]:
        """Per point of `xy` (P, 2): distance to and arc length at the nearest route point in [s_from, s_to]."""
        window = (self.s_at[1:] >= s_from) & (self.s_at[:-1] <= s_to)
        a, b, lengths = self.starts[window], self.ends[window], self.seg_len[window]
        u = np.einsum("pkd,kd->pk", xy[:, None] - a, b - a) / np.maximum(lengths**2, 1e-12)
        u = np.clip(u, 0.0, 1.0)
        distance = np.linalg.norm(a + u[..., None] * (b - a) - xy[:, None], axis=-1)
        best = np.argmin(distance, axis=1)
        rows = np.arange(len(xy))
        return distance[rows, best], self.s_at[:-1][window][best] + u[rows, best] * lengths[best]

    def project(self, xy: np.ndarray, s_from: float, s_to: float) -> float:
        return float(self.nearest(np.asarray(xy, dtype=float)[None, :2], s_from, s_to)[1][0])

    def turn_ahead_rad(self, s: float, within_m: float) -> float:
        """The largest change of heading between the route at `s` and the route up to `within_m` further on."""
        k = int(np.clip(np.searchsorted(self.s_at, s, side="right") - 1, 0, len(self.seg_len) - 1))
        ahead = (self.s_at[:-1] <= s + within_m) & (np.arange(len(self.seg_len)) >= k) & (self.seg_len > 1e-9)
        if not ahead.any():
            return 0.0
        d = self.ends - self.starts
        heading = np.arctan2(d[:, 1], d[:, 0])
        return float(np.abs(wrap_rad(heading[ahead] - heading[k])).max())

    def carrots(self, s_now: float, s: np.ndarray, lookahead_m: float, corner_rad: float) -> np.ndarray:
        """Per arc length of `s` (P,), the point `lookahead_m` on, unless the route turns by more than
        `corner_rad` at a corner between `s_now` and there: then that corner (so a sharp corner is driven
        to, not cut, by every arc: the robot turns on the spot there)."""
        d = self.ends - self.starts
        heading = np.arctan2(d[:, 1], d[:, 0])
        turns = np.abs(wrap_rad(np.diff(heading)))  # at vertex k + 1, between segments k and k + 1
        sharp = np.flatnonzero((turns > corner_rad) & (self.seg_len[1:] > 1e-9)) + 1
        ahead = self.point_at(s + lookahead_m)
        if not len(sharp):
            return ahead
        corner_s = self.s_at[sharp]
        k = min(int(np.searchsorted(corner_s, s_now + 0.05, side="right")), len(sharp) - 1)
        before = (corner_s[k] > s_now + 0.05) & (corner_s[k] < s + lookahead_m)
        return np.where(before[:, None], self.points[sharp[k]], ahead)

    def point_at(self, s: np.ndarray | float) -> np.ndarray:
        """The route's point(s) at arc length(s) `s`, clamped to its ends."""
        s = np.clip(s, 0.0, self.length_m)
        k = np.minimum(np.searchsorted(self.s_at, s, side="right") - 1, len(self.seg_len) - 1)
        u = (s - self.s_at[k]) / np.maximum(self.seg_len[k], 1e-12)
        return self.starts[k] + np.asarray(u)[..., None] * (self.ends[k] - self.starts[k])


class LocalController:
    """The local controller of one robot and one goal at a time; keeps its progress between cycles."""

    def __init__(self, limits: DriveLimits, config: ControllerConfig | None = None) -> None:
        self.limits = limits
        self.config = config or ControllerConfig()
        self.reset()

    def reset(self) -> None:
        """Forget route, progress and escapes (a new goal)."""
        self._route: Route | None = None
        self._path_key: bytes | None = None
        self._s = 0.0
        self._scan = np.zeros((0, 2))  # the last obstacle points given
        self._points = self._scan  # those of them within this cycle's reach
        self._best_progress = math.inf
        self._closest_m = math.inf
        self._stuck_cycles = 0
        self._escapes = 0
        self._escape_cycles = 0
        self._final_turn = False
        self._approaching = False
        self._turning = False  # turning in place toward the route this cycle: not a stall, however long
        self._aligning = False  # turning in place until the carrot is within `aligned_rad`
        self._stalled = False

    def command(
        self,
        pose_xyyaw: np.ndarray,
        velocity_vw: np.ndarray,
        path_xy: np.ndarray,
        obstacle_points_xy: np.ndarray | None,
        goal_pose: np.ndarray,
    ) -> Command:
        """This cycle's command. `obstacle_points_xy` (N, 2), building frame; None keeps the last ones."""
        pose = np.asarray(pose_xyyaw, dtype=float)
        velocity = np.asarray(velocity_vw, dtype=float)
        goal = np.asarray(goal_pose, dtype=float)
        self._take_route(np.asarray(path_xy, dtype=float), pose)
        if obstacle_points_xy is not None:
            self._scan = self._denoised(pose, np.asarray(obstacle_points_xy, dtype=float).reshape(-1, 2))
        self._points = self._near(pose, velocity)
        route = self._route
        assert route is not None
        self._s = route.project(pose[:2], self._s - 0.5, self._s + 2.0)
        if self._stalled:
            return self._hold(velocity, "stalled")
        goal_distance_m = math.dist(pose[:2], goal[:2])
        remaining_m = max(route.length_m - self._s, goal_distance_m)
        if not self._approaching and remaining_m < self.config.approach_m:
            self._approaching, self._best_progress = True, math.inf
        elif self._approaching and remaining_m > self.config.approach_m + 0.5:
            self._approaching = False  # pushed off: back to the route
        if goal_distance_m < self._closest_m - 1.0:
            self._closest_m, self._escapes = goal_distance_m, 0  # it got on: escapes start afresh
        progress = remaining_m + (0.25 * abs(float(wrap_rad(goal[2] - pose[2]))) if self._approaching else 0.0)
        if self._escape_cycles > 0:
            return self._escape(pose, velocity, progress)
        self._turning = False
        command = self._approach(pose, velocity, goal) if self._approaching else self._dwa(pose, velocity, remaining_m)
        if command is None or (not self._turning and self._no_progress(progress)):
            return self._start_escape(pose, velocity, progress)
        return command

    # ---- route and progress ---------------------------------------------------------------------------------
    def _take_route(self, path_xy: np.ndarray, pose: np.ndarray) -> None:
        key = path_xy.tobytes()
        if key == self._path_key:
            return
        self._route, self._path_key = Route(path_xy), key
        self._s = self._route.project(pose[:2], 0.0, self._route.length_m)
        self._best_progress, self._stuck_cycles = math.inf, 0
        self._approaching = self._final_turn = self._stalled = False

    def _denoised(self, pose: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
        """The scan's points with each range (from the base) the median of its `median_rays` neighbours in scan
        order: the range noise shrinks by about half, and edges (a door's jamb) stay sharp, as a mean's would not."""
        size = self.config.median_rays
        if size < 2 or len(points_xy) < size:
            return points_xy
        offset = points_xy - pose[:2]
        ranges = np.linalg.norm(offset, axis=1)
        median = ndimage.median_filter(ranges, size=size, mode="wrap")
        return pose[:2] + offset * (median / np.maximum(ranges, 1e-9))[:, None]

    def _near(self, pose: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """The obstacle points that an arc of this cycle's window can reach (the rest cannot matter)."""
        cfg, lim = self.config, self.limits
        speed_mps = max(abs(velocity[0]) + lim.max_accel_mps2 * cfg.period_s, cfg.escape_speed_mps)
        reach_m = speed_mps * cfg.horizon_s + lim.circumscribed_radius_m + cfg.comfortable_m + 0.1
        return self._scan[np.linalg.norm(self._scan - pose[:2], axis=1) < reach_m]

    def _no_progress(self, progress: float) -> bool:
        if progress < self._best_progress - self.config.min_progress_m:
            self._best_progress, self._stuck_cycles = progress, 0
            return False
        self._stuck_cycles += 1
        return self._stuck_cycles * self.config.period_s > self.config.stall_s

    # ---- driving ----------------------------------------------------------------------------------------------
    def _window(self, velocity: np.ndarray, v_cap: float, reverse: bool) -> tuple[np.ndarray, np.ndarray]:
        """Sampled (v, w) pairs (S,) reachable within one cycle, forward only (`reverse`: backward only), |v| at
        most `v_cap`."""
        cfg, lim = self.config, self.limits
        dv, dw = lim.max_accel_mps2 * cfg.period_s, lim.max_yaw_accel_radps2 * cfg.period_s
        if reverse:
            v_hi = min(velocity[0] + dv, 0.0)
            v_lo = min(max(velocity[0] - dv, -v_cap), v_hi)
        else:
            v_lo = max(velocity[0] - dv, 0.0)
            v_hi = max(min(velocity[0] + dv, lim.max_speed_mps, v_cap), v_lo)
        w_lo = max(velocity[1] - dw, -lim.max_yaw_rate_radps)
        w_hi = min(velocity[1] + dw, lim.max_yaw_rate_radps)
        v, w = np.meshgrid(np.linspace(v_lo, v_hi, cfg.speed_samples), np.linspace(w_lo, w_hi, cfg.yaw_rate_samples))
        v, w = v.ravel(), w.ravel()
        moving = (v > 1e-3) | (np.abs(w) > 1e-3)
        return v[moving], w[moving]

    def _clearances(self, pose: np.ndarray, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, ...]:
        """Rolled-out poses (S, T, 3), per arc (S,) the least footprint clearance until the robot could have
        stopped on it (a cycle, then braking at the limits) and over the whole horizon, and the distance (S,)
        it drives on the arc before its clearance first falls under `comfortable_m` (inf: never)."""
        cfg, lim = self.config, self.limits
        t = np.concatenate([[cfg.period_s], np.linspace(0.0, cfg.horizon_s, cfg.rollout_steps + 1)[1:]])
        poses = arcs(pose, v, w, t)
        clearance = footprint_clearance_m(poses, self._points, lim, signed=True)
        stop_s = cfg.period_s + np.maximum(np.abs(v) / lim.max_accel_mps2, np.abs(w) / lim.max_yaw_accel_radps2)
        # the first sample past the stop too: the arc overestimates the braking path, never misses it
        until_stop = t[None, :] <= (stop_s[:, None] + cfg.horizon_s / cfg.rollout_steps)
        narrow = clearance < cfg.comfortable_m
        narrow_in_m = np.where(narrow.any(axis=1), np.abs(v) * t[np.argmax(narrow, axis=1)], np.inf)
        return poses, np.where(until_stop, clearance, np.inf).min(axis=1), clearance.min(axis=1), narrow_in_m

    def _clearance_now_m(self, pose: np.ndarray) -> float:
        return float(footprint_clearance_m(pose[None], self._points, self.limits, signed=True)[0])

    def _admissible(self, pose: np.ndarray, clearance: np.ndarray) -> np.ndarray:
        """Arcs that keep the safety margin until a stop, or, where the robot is already closer (a door 5 cm
        wider each side than the base), get no closer than the scan's noise can explain, and never closer
        than the contact margin: else every scan's nearest noisy point blocks every arc in a narrow door."""
        cfg = self.config
        now = self._clearance_now_m(pose)
        floor = min(cfg.safety_margin_m, now - 1e-4, max(now - cfg.scan_noise_m, cfg.contact_margin_m))
        return clearance >= floor

    def _dwa(self, pose: np.ndarray, velocity: np.ndarray, remaining_m: float) -> Command | None:
        cfg, lim, route = self.config, self.limits, self._route
        assert route is not None
        # can stop at the goal, and the arcs end near it (not in the wall behind it)
        stop_mps = math.sqrt(2 * 0.5 * lim.max_accel_mps2 * remaining_m)
        v_cap = max(min(stop_mps, 1.5 * remaining_m / cfg.horizon_s), 0.5 * cfg.approach_speed_mps)
        if (
            route.turn_ahead_rad(self._s, velocity[0] ** 2 / (2 * 0.5 * lim.max_accel_mps2) + 1.0)
            > cfg.turn_in_place_rad
        ):
            v_cap = min(v_cap, cfg.approach_speed_mps)  # slow enough to turn in place at the corner
        if self._clearance_now_m(pose) < cfg.comfortable_m:
            v_cap = min(v_cap, cfg.narrow_speed_mps)  # a narrow passage: slow, so the footprint check keeps up
        turn = self._turn_to_route(pose, velocity)
        if turn is not None:
            self._turning = True
            return turn
        # the route goes on behind the base and it cannot turn round here (a passage narrower than the turning
        # circle): it backs along the route, slowly, until it can
        carrot = self._carrot()
        behind = abs(float(wrap_rad(math.atan2(carrot[1] - pose[1], carrot[0] - pose[0]) - pose[2]))) > math.pi / 2
        reverse = self._aligning and behind and velocity[0] < cfg.approach_speed_mps
        if reverse:
            v_cap = min(v_cap, cfg.narrow_speed_mps)
        v, w = self._window(velocity, v_cap, reverse)
        if len(v) == 0:
            return None
        poses, stop_clearance, clearance, narrow_in_m = self._clearances(pose, v, w)
        ok = self._admissible(pose, stop_clearance)
        if not ok.any():
            return None
        # no faster than it can brake to the narrow speed before the footprint gets narrow (a door ahead)
        braked = np.abs(v) <= np.sqrt(cfg.narrow_speed_mps**2 + 2 * 0.5 * lim.max_accel_mps2 * narrow_in_m)
        ok &= braked if (ok & braked).any() else np.abs(v) <= np.abs(v[ok]).min() + 1e-9
        v, w, poses, clearance = v[ok], w[ok], poses[ok], clearance[ok]
        end = poses[:, -1]
        reach_m = lim.max_speed_mps * cfg.horizon_s + 1.0
        _, s_end = route.nearest(end[:, :2], self._s - 0.5, self._s + reach_m)
        along = poses[:, 1::4, :2]  # the arc's mean distance off the route: every arc starts where the robot
        # is, so the worst would be the present offset on every arc, and none would be preferred for closing it
        off_route_m = route.nearest(along.reshape(-1, 2), self._s - 0.5, self._s + reach_m)[0]
        off_route_m = off_route_m.reshape(along.shape[:2]).mean(axis=1)
        to_carrot = route.carrots(self._s, s_end, cfg.lookahead_m, cfg.turn_in_place_rad) - end[:, :2]
        facing = end[:, 2] + (math.pi if reverse else 0.0)  # backing: its rear leads
        heading_error = np.abs(wrap_rad(np.arctan2(to_carrot[:, 1], to_carrot[:, 0]) - facing))
        near_carrot = np.linalg.norm(to_carrot, axis=1) < 0.1  # on top of it: no heading to keep
        cost = (
            -cfg.weight_progress * (s_end - self._s)
            + cfg.weight_path * off_route_m
            + cfg.weight_heading * np.where(near_carrot, 0.0, heading_error)
            + cfg.weight_clearance * np.maximum(cfg.comfortable_m - clearance, 0.0)
        )
        best = int(np.argmin(cost))
        return Command(float(v[best]), float(w[best]), "driving")

    def _carrot(self) -> np.ndarray:
        assert self._route is not None
        cfg = self.config
        return self._route.carrots(self._s, np.array([self._s]), cfg.lookahead_m, cfg.turn_in_place_rad)[0]

    def _turn_to_route(self, pose: np.ndarray, velocity: np.ndarray) -> Command | None:
        """Turning in place toward the carrot when the route turns away sharply and turning there is clear:
        a long footprint cannot swing round a sharp corner (or through a door) on an arc."""
        cfg, route = self.config, self._route
        assert route is not None
        carrot = self._carrot()
        error = float(wrap_rad(math.atan2(carrot[1] - pose[1], carrot[0] - pose[0]) - pose[2]))
        self._aligning = abs(error) >= (cfg.aligned_rad if self._aligning else cfg.turn_in_place_rad)
        if not self._aligning or abs(velocity[0]) > cfg.approach_speed_mps:
            return None
        command = self._limited(velocity, 0.0, self._turn_rate(error))
        return command if self._turn_clear(pose, error) else None

    def _turn_clear(self, pose: np.ndarray, turn_rad: float) -> bool:
        """Whether turning in place by `turn_rad` (its sign the direction; up to the horizon's worth) is admissible."""
        cfg = self.config
        w = math.copysign(self.limits.max_yaw_rate_radps, turn_rad) * min(abs(turn_rad) / cfg.horizon_s, 1.0)
        _, _, clearance, _ = self._clearances(pose, np.array([0.0]), np.array([w]))  # the whole turn
        return bool(self._admissible(pose, clearance)[0])

    def _approach(self, pose: np.ndarray, velocity: np.ndarray, goal: np.ndarray) -> Command | None:
        """Face the goal point, drive onto it (backing when it is just behind), then turn to the goal's yaw."""
        cfg, lim = self.config, self.limits
        offset = goal[:2] - pose[:2]
        distance_m = float(np.linalg.norm(offset))
        if distance_m < 0.4 * cfg.position_tolerance_m:
            self._final_turn = True
        elif distance_m > 0.9 * cfg.position_tolerance_m:
            self._final_turn = False
        if self._final_turn:
            yaw_error = float(wrap_rad(goal[2] - pose[2]))
            at_rest = abs(velocity[0]) < 0.01 and abs(velocity[1]) < 0.02
            if abs(yaw_error) < 0.75 * cfg.yaw_tolerance_rad and at_rest:
                return Command(0.0, 0.0, "reached")
            # the shorter way round unless its sweep meets something, else the longer (else: no command, escape)
            for turn_rad in (yaw_error, yaw_error - math.copysign(2 * math.pi, yaw_error)):
                if abs(turn_rad) < math.radians(10) or self._turn_clear(pose, turn_rad):
                    return self._limited(velocity, 0.0, self._turn_rate(turn_rad))
            return None
        bearing = float(wrap_rad(math.atan2(offset[1], offset[0]) - pose[2]))
        forward_m = math.cos(bearing) * distance_m
        heading_error = bearing if forward_m >= 0 or distance_m > 0.3 else float(wrap_rad(bearing + math.pi))
        if forward_m < 0 and distance_m > 0.3:
            forward_m = 0.0  # far behind: turn toward it first
        v_stop = math.sqrt(2 * 0.5 * lim.max_accel_mps2 * abs(forward_m))
        v = math.copysign(min(cfg.approach_speed_mps, v_stop, 1.5 * abs(forward_m)), forward_m)
        v *= max(0.0, math.cos(heading_error)) ** 4  # turn first when far off the line
        command = self._limited(velocity, v, self._turn_rate(heading_error))
        _, stop_clearance, _, _ = self._clearances(pose, np.array([command.v_mps]), np.array([command.w_radps]))
        return command if self._admissible(pose, stop_clearance)[0] else None

    def _turn_rate(self, angle_rad: float) -> float:
        """A yaw rate that turns by `angle_rad` and can still stop there at the yaw acceleration limit."""
        lim = self.limits
        w_stop = math.sqrt(2 * 0.5 * lim.max_yaw_accel_radps2 * abs(angle_rad))
        return math.copysign(min(lim.max_yaw_rate_radps, w_stop, 2.0 * abs(angle_rad)), angle_rad)

    def _limited(self, velocity: np.ndarray, v: float, w: float, status: Status = "driving") -> Command:
        """(v, w) moved from `velocity` no more than one cycle's accelerations allow."""
        cfg, lim = self.config, self.limits
        dv, dw = lim.max_accel_mps2 * cfg.period_s, lim.max_yaw_accel_radps2 * cfg.period_s
        v = float(np.clip(np.clip(v, -lim.max_speed_mps, lim.max_speed_mps), velocity[0] - dv, velocity[0] + dv))
        w = float(
            np.clip(np.clip(w, -lim.max_yaw_rate_radps, lim.max_yaw_rate_radps), velocity[1] - dw, velocity[1] + dw)
        )
        return Command(v, w, status)

    def _hold(self, velocity: np.ndarray, status: Status) -> Command:
        return self._limited(velocity, 0.0, 0.0, status)

    # ---- escape -------------------------------------------------------------------------------------------------
    def _start_escape(self, pose: np.ndarray, velocity: np.ndarray, progress: float) -> Command:
        self._escapes += 1
        if self._escapes > self.config.max_escapes:
            self._stalled = True
            return self._hold(velocity, "stalled")
        self._escape_cycles = max(round(self.config.escape_s / self.config.period_s), 1)
        return self._escape(pose, velocity, progress)

    def _escape(self, pose: np.ndarray, velocity: np.ndarray, progress: float) -> Command:
        """Turn toward the carrot where turning is clear, else back off turning toward it, else straight back, where
        that is clear; then ask to replan."""
        self._escape_cycles -= 1
        if self._escape_cycles == 0:
            self._best_progress, self._stuck_cycles = progress, 0
            return self._hold(velocity, "replan")
        cfg, lim, route = self.config, self.limits, self._route
        assert route is not None
        carrot = self._carrot()
        error = float(wrap_rad(math.atan2(carrot[1] - pose[1], carrot[0] - pose[0]) - pose[2]))
        turn = math.copysign(lim.max_yaw_rate_radps, error if abs(error) > 1e-3 else 1.0)
        back = -cfg.escape_speed_mps
        # backing while turning toward the carrot swings a long base round a corner it cannot turn at on the spot
        candidates = [(0.0, turn), (back, turn / 2), (back, 0.0), (0.0, -turn)]
        if abs(error) < math.radians(20):
            candidates = [(back, 0.0), (back, turn / 2), (0.0, turn), (0.0, -turn)]  # the way ahead is blocked
        v = np.array([c[0] for c in candidates])
        w = np.array([c[1] for c in candidates])
        # checked over the whole horizon: a turn in place at half its rate (a second's turn), a backing arc as
        # commanded (the sweep of an arc depends on its rate)
        _, _, clearance, _ = self._clearances(pose, v, np.where(v == 0.0, w * 0.5, w))
        ok = self._admissible(pose, clearance)
        if not ok.any():
            return self._hold(velocity, "driving")
        k = int(np.argmax(ok))
        return self._limited(velocity, float(v[k]), float(w[k]))
