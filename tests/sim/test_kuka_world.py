"""The simulated site: the gripper's capture and centring, release onto the course below, the move hook,
the shared clock, and the base camera's view of the markers."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from app.assembly.design import parse_design
from app.geometry.transforms import T_from_xyzabc, inv, make_T, rotation_angle_rad
from app.vision.pipeline import FramePoseEstimator
from sim.scene import site_for_design
from sim.world import AssemblyWorld, SimClock

DESIGN = json.loads((Path(__file__).parents[2] / "examples" / "curved-wall.json").read_text())


def world_with_block(T_building_block: np.ndarray) -> AssemblyWorld:
    world = AssemblyWorld(T_from_xyzabc([0.1, 0.0, 0.0], [10.0, 0.0, 0.0]))
    world.add_block("b", T_building_block)
    return world


def test_closing_around_a_block_centres_it_between_the_fingers_and_carries_it():
    T_block = T_from_xyzabc([1.0, -0.5, 0.01], [30.0, 0.0, 0.0])
    world = world_with_block(T_block)
    # The tool 8 mm off across the block, 5 mm along it, 4 degrees off in yaw: within the gripper's range.
    T_building_tcp = T_block @ T_from_xyzabc([0.005, 0.008, 0.0], [4.0, 0.0, 0.0])
    T_base_tcp = inv(world.T_building_base) @ T_building_tcp
    along_before = (inv(T_building_tcp) @ T_block)[0, 3]
    world.gripper_switched(True, T_base_tcp)
    assert world.held == "b" and world.blocks["b"].state == "held"
    T_tcp_block = inv(T_building_tcp) @ world.blocks["b"].T_building_block
    assert abs(T_tcp_block[1, 3]) < 1e-9  # centred between the fingers
    assert rotation_angle_rad(T_tcp_block[:3, :3], np.eye(3)) < 1e-9  # squared to the fingers
    assert T_tcp_block[0, 3] == pytest.approx(along_before)  # along its length it stays where it was
    assert along_before == pytest.approx(-0.0055, abs=1e-4)
    world.tool_moved(T_base_tcp @ make_T(t=(0.0, 0.0, 0.3)))
    assert world.blocks["b"].T_building_block[2, 3] == pytest.approx(0.31, abs=1e-6)


def test_closing_beside_a_block_grasps_nothing():
    T_block = T_from_xyzabc([1.0, -0.5, 0.01], [0.0, 0.0, 0.0])
    world = world_with_block(T_block)
    T_base_tcp = inv(world.T_building_base) @ T_block @ make_T(t=(0.0, 0.03, 0.0))
    world.gripper_switched(True, T_base_tcp)
    assert world.held is None and world.blocks["b"].state == "staged"


def test_a_released_block_lies_flat_on_the_two_blocks_below_it():
    world = AssemblyWorld(np.eye(4))
    world.add_block("left", T_from_xyzabc([0.0, 0.0, 0.01], [0, 0, 0]))
    world.add_block("right", T_from_xyzabc([0.175, 0.0, 0.01], [0, 0, 0]))
    world.add_block("top", T_from_xyzabc([0.5, 0.5, 0.01], [0, 0, 0]))
    # Grasped, then held over the joint between the two, 3 mm high and tilted 2 degrees: released.
    T_grasp = world.blocks["top"].T_building_block
    world.gripper_switched(True, T_grasp)
    T_release = T_from_xyzabc([0.0875, 0.0, 0.033], [15.0, 2.0, 0.0])
    world.tool_moved(T_release)
    world.gripper_switched(False, T_release)
    top = world.blocks["top"]
    assert top.state == "placed" and world.held is None
    assert top.T_building_block[2, 3] == pytest.approx(0.03)  # on the 20 mm tops, centre 10 mm higher
    assert rotation_angle_rad(top.T_building_block[:3, :3], T_from_xyzabc([0, 0, 0], [15.0, 0, 0])[:3, :3]) < 1e-6
    assert np.allclose(top.T_building_block[:2, 3], [0.0875, 0.0])


def test_move_block_hook_moves_staged_blocks_only():
    world = world_with_block(T_from_xyzabc([1.0, -0.5, 0.01], [0, 0, 0]))
    moved = T_from_xyzabc([1.2, -0.8, 0.01], [40, 0, 0])
    world.move_block("b", moved)
    assert np.allclose(world.blocks["b"].T_building_block, moved)
    world.gripper_switched(True, inv(world.T_building_base) @ moved)
    with pytest.raises(ValueError, match="gripper"):
        world.move_block("b", T_from_xyzabc([0, 0, 0.01], [0, 0, 0]))


def test_sim_clock_is_paced_by_its_master_and_waits_in_simulated_time():
    clock = SimClock(scale=20.0)
    start = time.monotonic()
    woke = []
    sleeper = threading.Thread(target=lambda: woke.append(clock.sleep_s(0.5, wall_timeout_s=5.0)))
    sleeper.start()
    for k in range(1, 101):  # 100 cycles of 12 ms = 1.2 simulated s = 60 ms of wall at scale 20
        clock.advance_to(k * 0.012)
    sleeper.join()
    assert woke == [True]
    assert clock.now_s() == pytest.approx(1.2)
    assert time.monotonic() - start >= 1.2 / 20.0 * 0.9
    assert clock.wall_duration_s(1.2) == pytest.approx(0.06)
    with pytest.raises(ValueError):
        SimClock(0.0)


def test_base_camera_sees_the_building_marker_and_every_staged_block_accurately():
    """T_base_frame = T_base_camera T_camera_bundle inv(T_frame_bundle) against the truth, with noise."""
    site = site_for_design(parse_design(DESIGN))
    estimator = FramePoseEstimator(site.camera, 0.056, site.bundles)
    seen = estimator.process(site.render(seed=3))
    frames = site.frames()
    T_base_building = inv(site.world.T_building_base)
    found = {}
    for bundle in seen.bundles:
        frame, T_frame_bundle = frames[bundle.name]
        found[frame] = site.T_base_camera @ bundle.T_camera_bundle @ inv(T_frame_bundle)
    assert set(found) == {"building"} | set(site.block_bundles)
    e = inv(T_base_building) @ found["building"]
    assert np.linalg.norm(e[:2, 3]) < 0.001 and math.degrees(rotation_angle_rad(e[:3, :3], np.eye(3))) < 0.3
    height = site.world.blocks["block100"].size_m[2]
    for name in site.block_bundles:
        T_base_top = T_base_building @ site.world.blocks[name].T_building_block @ make_T(t=(0, 0, height / 2))
        e = inv(T_base_top) @ found[name]
        assert np.linalg.norm(e[:2, 3]) < 0.003, name  # horizontal, in the block's own axes
        yaw = math.degrees(math.atan2(e[1, 0], e[0, 0]))
        assert abs(yaw) < 1.0, name


def test_a_design_without_staging_gets_one_staged_block_per_wall_block_in_view():
    design = {k: v for k, v in DESIGN.items() if k != "staging"}
    site = site_for_design(parse_design(design))
    assert sorted(site.world.blocks) == sorted(f"block{i}" for i in range(24))
    seen = FramePoseEstimator(site.camera, 0.056, site.bundles).process(site.render(seed=1))
    assert {b.name for b in seen.bundles} == {site.marker.name} | set(site.block_bundles)
