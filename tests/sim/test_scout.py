"""The Scout 2.0's drive model, its lidar and the simulated robot, against known truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.navigation.grid import OccupancyGrid
from app.robots.scout.drive import SCOUT_2, Pose2D, integrate_arc, wrap_angle_rad
from app.robots.scout.lidar import PlanarLidar, RayCaster, frontal_range_m
from app.robots.scout.ptz import PtzMount
from sim.scout import Box, OdometryErrors, SimulatedScout, with_boxes

RES_M = 0.05


def box_room(width_m: float = 12.0, depth_m: float = 8.0) -> OccupancyGrid:
    """A room whose walls are one cell thick: free inside x in [0, width], y in [0, depth]."""
    cols, rows = round(width_m / RES_M) + 2, round(depth_m / RES_M) + 2
    occupied = np.zeros((rows, cols), dtype=bool)
    occupied[[0, -1], :] = True
    occupied[:, [0, -1]] = True
    return OccupancyGrid(occupied, RES_M, (-RES_M, -RES_M))


# ---- drive model -----------------------------------------------------------------------------------------


def test_an_arc_at_constant_velocity_is_integrated_exactly() -> None:
    # a quarter circle of radius 2 m at 0.5 m/s: pi s, from (0, 0) heading +x to (2, 2) heading +y
    v, w = 0.5, 0.25
    end = integrate_arc(Pose2D(0.0, 0.0, 0.0), v, w, math.pi / 2 / w)
    assert end.x_m == pytest.approx(2.0, abs=1e-12)
    assert end.y_m == pytest.approx(2.0, abs=1e-12)
    assert end.yaw_rad == pytest.approx(math.pi / 2, abs=1e-12)
    # in 1000 small steps, the same place: the integration has no step error
    pose = Pose2D(0.0, 0.0, 0.0)
    for _ in range(1000):
        pose = integrate_arc(pose, v, w, math.pi / 2 / w / 1000)
    assert np.allclose(pose, end, atol=1e-9)
    straight = integrate_arc(Pose2D(1.0, 1.0, math.pi / 4), 1.0, 0.0, math.sqrt(2.0))
    assert np.allclose(straight, (2.0, 2.0, math.pi / 4), atol=1e-12)


def test_the_simulated_base_holds_a_commanded_arc() -> None:
    scout = SimulatedScout(box_room(40.0, 40.0), Pose2D(20.0, 18.0, 0.0), odometry_errors=OdometryErrors(0, 0, 0))
    with scout._lock:
        scout._velocity = (0.5, 0.25)  # already at speed: then the arc is the exact circle
    scout.command_velocity(0.5, 0.25)
    scout.advance(math.pi / 2 / 0.25)
    assert np.allclose(scout.pose, (22.0, 20.0, math.pi / 2), atol=1e-9)
    assert np.allclose(scout.odometry(), scout.pose, atol=1e-9)  # odometry without errors is the truth
    assert scout.truth.distance_m == pytest.approx(math.pi, rel=1e-4)


def test_speed_and_acceleration_stay_within_the_scout_limits() -> None:
    scout = SimulatedScout(box_room(40.0, 40.0), Pose2D(2.0, 20.0, 0.0))
    scout.command_velocity(5.0, 3.0)  # beyond what it can do: clamped to 1.5 m/s and 0.785 rad/s
    dt = scout.physics_dt_s
    speeds = []
    for _ in range(300):
        scout.advance(dt)
        speeds.append(scout.velocity)
    v, w = np.array(speeds).T
    assert v.max() == pytest.approx(SCOUT_2.max_linear_speed_m_s)
    assert w.max() == pytest.approx(SCOUT_2.max_angular_speed_rad_s)
    assert np.abs(np.diff(v, prepend=0.0)).max() <= SCOUT_2.max_linear_accel_m_s2 * dt + 1e-12
    assert np.abs(np.diff(w, prepend=0.0)).max() <= SCOUT_2.max_angular_accel_rad_s2 * dt + 1e-12
    # 1.5 m/s is reached after 1.5 s at 1 m/s^2, not before
    assert v[round(1.4 / dt)] < 1.5 and v[round(1.5 / dt)] == pytest.approx(1.5)
    assert SCOUT_2.clamp(-9.0, -9.0) == (-1.5, -0.7853)


def test_wheel_speeds_and_body_velocity_are_inverse() -> None:
    left, right = SCOUT_2.wheel_speeds(0.8, 0.5)
    assert right - left == pytest.approx(0.5 * SCOUT_2.effective_track_m)
    assert SCOUT_2.body_velocity(left, right) == pytest.approx((0.8, 0.5))
    assert SCOUT_2.inscribed_radius_m == pytest.approx(0.3495)
    assert SCOUT_2.circumscribed_radius_m == pytest.approx(math.hypot(0.465, 0.3495))


def test_wrap_angle() -> None:
    assert wrap_angle_rad(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle_rad(-3 * math.pi / 2) == pytest.approx(math.pi / 2)


# ---- odometry -------------------------------------------------------------------------------------------


def _drive_square(seed: int) -> SimulatedScout:
    """Four 6 m sides and four quarter turns in place, about 28 s."""
    scout = SimulatedScout(box_room(12.0, 12.0), Pose2D(3.0, 3.0, 0.0), seed=seed)
    for _ in range(4):
        scout.command_velocity(1.0, 0.0)
        scout.advance(5.5)
        scout.command_velocity(0.0, 0.0)
        scout.advance(1.0)
        scout.command_velocity(0.0, 0.5)
        scout.advance(math.pi)
        scout.command_velocity(0.0, 0.0)
        scout.advance(1.0)
    return scout


def test_odometry_drift_is_seeded_and_bounded() -> None:
    a, again, other = _drive_square(1), _drive_square(1), _drive_square(2)
    assert a.odometry() == again.odometry() and a.pose == again.pose  # the same seed, the same drift
    drifts = []
    for scout in (a, other):
        position_error_m = math.dist(scout.odometry()[:2], scout.pose[:2])
        heading_error_rad = abs(wrap_angle_rad(scout.odometry().yaw_rad - scout.pose.yaw_rad))
        drifts.append(position_error_m)
        # it drifts (the errors are there) but stays that of a well-kept wheel odometry: under 2 % of the
        # distance and 5 degrees over 24 m and a full turn
        assert 0.0 < position_error_m < 0.02 * scout.truth.distance_m
        assert 0.0 < heading_error_rad < math.radians(5.0)
        assert scout.truth.distance_m == pytest.approx(22.0, rel=1e-3)  # 5.5 m a side, ramps included
    assert drifts[0] != drifts[1]


# ---- lidar ----------------------------------------------------------------------------------------------


def test_lidar_ranges_in_a_box_room_are_the_analytic_distances() -> None:
    room = box_room(12.0, 8.0)
    lidar = PlanarLidar(beam_count=360, range_max_m=30.0)
    x, y, yaw = 3.3, 2.1, math.radians(20.0)
    ranges = lidar.scan(RayCaster(room), Pose2D(x, y, yaw))
    angles = yaw + lidar.angles_rad
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        to_x = np.where(c > 0, (12.0 - x) / c, np.where(c < 0, -x / c, np.inf))
        to_y = np.where(s > 0, (8.0 - y) / s, np.where(s < 0, -y / s, np.inf))
    expected = np.minimum(to_x, to_y)
    assert np.abs(ranges - expected).max() < 1e-6  # exactly where the ray crosses into the wall cell
    noisy = lidar.scan(RayCaster(room), Pose2D(x, y, yaw), np.random.default_rng(0))
    assert 0.01 < np.std(noisy - expected) < 0.03  # sigma 2 cm
    # ray 0 is straight ahead: the frontal range D
    assert frontal_range_m(ranges) == pytest.approx(expected[0])
    points = lidar.points_xy(Pose2D(x, y, yaw), ranges)
    on_wall = np.minimum.reduce([points[:, 0], 12.0 - points[:, 0], points[:, 1], 8.0 - points[:, 1]])
    assert np.abs(on_wall).max() < 1e-9


def test_lidar_sees_an_obstacle_and_nothing_beyond_its_range() -> None:
    room = with_boxes(box_room(12.0, 8.0), [Box(6.0, 4.0, 1.2, 0.8)])  # a pallet 1.2 x 0.8 m
    lidar = PlanarLidar(range_max_m=2.0, mount_x_m=0.2)
    ranges = lidar.scan(RayCaster(room), Pose2D(3.2, 4.0, 0.0))
    assert frontal_range_m(ranges) == pytest.approx(6.0 - 0.6 - 3.4, abs=RES_M)
    assert np.isinf(ranges[180])  # the wall behind is 3.4 m away, beyond 2 m


def test_the_scout_stops_at_contact_instead_of_entering_a_wall() -> None:
    scout = SimulatedScout(box_room(6.0, 4.0), Pose2D(3.0, 2.0, 0.0))
    scout.command_velocity(1.5, 0.0)
    scout.advance(6.0)
    assert scout.truth.contacts > 0 and scout.velocity == (0.0, 0.0)
    front_m = scout.pose.x_m + SCOUT_2.length_m / 2
    assert 6.0 - 2 * RES_M < front_m < 6.0  # within a cell or two of the wall, never in it
    with pytest.raises(ValueError, match="stands in an obstacle"):
        SimulatedScout(box_room(6.0, 4.0), Pose2D(0.1, 2.0, 0.0))


def test_the_ptz_camera_looks_ahead_and_down() -> None:
    mount = PtzMount((0.25, 0.0, 1.0))
    T = mount.T_base_camera()
    assert np.allclose(T[:3, 2], (1.0, 0.0, 0.0)) and np.allclose(T[:3, 0], (0.0, -1.0, 0.0))
    T = mount.T_base_camera(pan_rad=math.pi / 2, tilt_rad=math.radians(30.0))
    assert np.allclose(T[:3, 2], (0.0, math.cos(math.radians(30)), -0.5))  # looks left, 30 degrees down
    scout = SimulatedScout(box_room(), Pose2D(2.0, 3.0, math.pi))
    assert np.allclose(scout.T_building_camera()[:3, 3], (1.75, 3.0, 1.0))
