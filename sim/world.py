"""The simulated assembly site: simulated time, the robot's place, the blocks and what the gripper does.

All poses here are truth in the ``building`` frame (the site frame the building marker defines). Blocks
are boxes (``size_m``: length x width x height along the block frame's x, y, z; the block frame's origin at
the box centre, z up). A block is ``staged`` (lying where it was delivered), ``held`` (in the gripper) or
``placed`` (released somewhere).

The gripper is a two-finger parallel gripper closing along the tool's y axis. When it closes around a
block (the tool point within the block, laterally within ``capture_tolerance_m`` of its width and within
``capture_yaw_deg`` of its long axis), the fingers centre the block between them and square it to the
tool: the first paper's "error compensated by the tolerance of the gripper". An open gripper lets the
block fall straight down onto what is under it (the top of a block or the floor), lying flat.
:meth:`AssemblyWorld.move_block` is the test hook that moves a staged block during a run (Fig. 7 e-h);
:meth:`AssemblyWorld.snapshot` and :meth:`AssemblyWorld.restore` carry the site over a restart.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.geometry.transforms import R_to_euler_zyx_deg, euler_zyx_deg_to_R, inv, make_T


class SimClock:
    """Simulated seconds shared by the controller, the camera and every worker of one simulation.

    The simulated KUKA controller is the time master: each RSI cycle it calls :meth:`advance_to`, which
    paces simulated time to at most ``scale`` times the wall clock (scale 1: the real cycle). When the
    host is too slow for that, simulated time runs slower instead of skipping cycles, so a loaded machine
    changes how long a run takes, never what happens in it. Time starts at 0 and stands still while no
    controller runs.
    """

    def __init__(self, scale: float = 1.0) -> None:
        if not scale > 0:
            raise ValueError("time scale must be positive")
        self.scale = float(scale)
        self._t_s = 0.0
        self._wall_origin_s = time.monotonic()
        self._changed = threading.Condition()

    @staticmethod
    def wall_now_s() -> float:
        """Monotonic wall-clock seconds."""
        return time.monotonic()

    def now_s(self) -> float:
        """Simulated seconds since the clock started."""
        return self._t_s

    def wall_duration_s(self, sim_s: float) -> float:
        """How many wall seconds ``sim_s`` simulated seconds take at full pace."""
        return sim_s / self.scale

    def wall_time_s(self, t_s: float) -> float:
        """The wall-clock time (:meth:`wall_now_s`) at which simulated time ``t_s`` falls due at full pace:
        the RSI controller's deadline for a cycle's reply is the next cycle's start, whatever the sensor does."""
        return self._wall_origin_s + t_s / self.scale

    def advance_to(self, t_s: float, max_lag_s: float = 0.05) -> None:
        """Move simulated time on to ``t_s``, waiting until the wall clock allows it. When the host is more
        than ``max_lag_s`` wall seconds behind, simulated time carries on from now rather than racing to
        catch up (the RSI controller allows half a cycle, so its cycles never come in bursts)."""
        lag_s = self._wall_origin_s + t_s / self.scale - time.monotonic()
        if lag_s > 0:
            time.sleep(lag_s)
        elif lag_s < -max_lag_s:
            self._wall_origin_s -= lag_s
        with self._changed:
            self._t_s = max(self._t_s, t_s)
            self._changed.notify_all()

    def sleep_s(self, sim_s: float, wall_timeout_s: float | None = None) -> bool:
        """Wait ``sim_s`` simulated seconds (False when ``wall_timeout_s`` passed first)."""
        until = self._t_s + sim_s
        with self._changed:
            return self._changed.wait_for(lambda: self._t_s >= until, timeout=wall_timeout_s)


@dataclass
class Block:
    """One building block: ``T_building_block`` is its true pose (box centre, z up)."""

    name: str
    T_building_block: np.ndarray
    size_m: tuple[float, float, float] = (0.17, 0.07, 0.02)
    state: str = "staged"  # staged | held | placed


@dataclass
class GripperModel:
    """How forgiving the fingers are: lateral and yaw capture range, and the vertical range of the tool
    point about the block's centre in which the fingers still reach it."""

    capture_tolerance_m: float = 0.02
    capture_yaw_deg: float = 12.0
    capture_height_m: float = 0.03


@dataclass
class AssemblyWorld:
    """Blocks and the robot base on the site; implements the controller's tool listener (thread-safe)."""

    T_building_base: np.ndarray
    blocks: dict[str, Block] = field(default_factory=dict)
    gripper: GripperModel = field(default_factory=GripperModel)
    floor_z_m: float = 0.0
    held: str | None = None
    grasp_offsets_m: dict[str, np.ndarray] = field(default_factory=dict)  # block centre in the tool frame at grasp
    _T_tcp_held: np.ndarray | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def add_block(self, name: str, T_building_block: np.ndarray, size_m=(0.17, 0.07, 0.02)) -> Block:
        """Stage a new block at ``T_building_block``."""
        block = Block(name, np.array(T_building_block, dtype=float), tuple(size_m))
        with self._lock:
            self.blocks[name] = block
        return block

    def block_poses(self) -> dict[str, tuple[np.ndarray, str]]:
        """Name -> (true ``T_building_block``, state): a consistent snapshot."""
        with self._lock:
            return {n: (b.T_building_block.copy(), b.state) for n, b in self.blocks.items()}

    def move_block(self, name: str, T_building_block: np.ndarray) -> None:
        """Test hook: somebody moves a block that is not in the gripper."""
        with self._lock:
            block = self.blocks[name]
            if block.state == "held":
                raise ValueError(f"{name} is in the gripper")
            block.T_building_block = np.array(T_building_block, dtype=float)

    def snapshot(self) -> dict[str, Any]:
        """The blocks as they lie now, and the one in the gripper with its grasp, as JSON: what a simulation
        started again on the same site restores (:meth:`restore`)."""
        with self._lock:
            return {
                "blocks": {
                    name: {"T_building_block": block.T_building_block.tolist(), "state": block.state}
                    for name, block in self.blocks.items()
                },
                "held": self.held,
                "T_tcp_held": None if self._T_tcp_held is None else self._T_tcp_held.tolist(),
                "grasp_offsets_m": {name: p.tolist() for name, p in self.grasp_offsets_m.items()},
            }

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Put every block back as a :meth:`snapshot` of this site has it (``ValueError`` for another site's)."""
        stored = snapshot["blocks"]
        if set(stored) != set(self.blocks):
            raise ValueError("the stored simulated site has other blocks than this one")
        with self._lock:
            for name, block in stored.items():
                self.blocks[name].T_building_block = np.array(block["T_building_block"], dtype=float)
                self.blocks[name].state = str(block["state"])
            held = snapshot["T_tcp_held"]
            self.held = snapshot["held"]
            self._T_tcp_held = None if held is None else np.array(held, dtype=float)
            self.grasp_offsets_m = {n: np.array(p, dtype=float) for n, p in snapshot["grasp_offsets_m"].items()}

    # ---- the controller's tool listener ----------------------------------------------------------
    def tool_moved(self, T_base_tcp: np.ndarray) -> None:
        """A held block goes where the tool goes."""
        with self._lock:
            if self.held is not None:
                self.blocks[self.held].T_building_block = self.T_building_base @ T_base_tcp @ self._T_tcp_held

    def gripper_switched(self, closed: bool, T_base_tcp: np.ndarray) -> None:
        """Closing grasps the block between the fingers (if any); opening drops the held block."""
        T_building_tcp = self.T_building_base @ T_base_tcp
        with self._lock:
            if closed:
                self._grasp(T_building_tcp)
            elif self.held is not None:
                block = self.blocks[self.held]
                block.T_building_block = self._settled(block)
                block.state = "placed"
                self.held, self._T_tcp_held = None, None

    def _grasp(self, T_building_tcp: np.ndarray) -> None:
        g = self.gripper
        for block in self.blocks.values():
            if block.state == "held":
                continue
            T_tcp_block = inv(T_building_tcp) @ block.T_building_block
            p = T_tcp_block[:3, 3]  # block centre in tool coordinates
            length, _width, height = block.size_m
            # yaw of the block's long axis about the tool's z, folded to (-90, 90]: the box is symmetric
            yaw_deg = math.degrees(math.atan2(T_tcp_block[1, 0], T_tcp_block[0, 0]))
            yaw_deg = (yaw_deg + 90.0) % 180.0 - 90.0
            if (
                abs(p[0]) <= length / 2
                and abs(p[1]) <= g.capture_tolerance_m
                and abs(p[2]) <= height / 2 + g.capture_height_m
                and abs(yaw_deg) <= g.capture_yaw_deg
            ):
                self.grasp_offsets_m[block.name] = p.copy()
                flip = 180.0 if abs(math.degrees(math.atan2(T_tcp_block[1, 0], T_tcp_block[0, 0]))) > 90 else 0.0
                # The fingers centre the block on the tool's x-z plane and square it to the tool.
                self._T_tcp_held = make_T(euler_zyx_deg_to_R(flip, 0.0, 0.0), [p[0], 0.0, p[2]])
                block.T_building_block = T_building_tcp @ self._T_tcp_held
                block.state = "held"
                self.held = block.name
                return

    def _settled(self, falling: Block) -> np.ndarray:
        """Where a released block comes to rest: flat, on the highest top below its centre."""
        centre = falling.T_building_block[:3, 3]
        # Points along the block's long axis: a running bond rests on two blocks, across a joint.
        along = [(f * falling.size_m[0], 0.0, 0.0, 1.0) for f in (-0.4, -0.2, 0.0, 0.2, 0.4)]
        footprint = (falling.T_building_block @ np.array(along).T).T
        support_z = self.floor_z_m
        for other in self.blocks.values():
            if other is falling:
                continue
            local = (inv(other.T_building_block) @ footprint.T).T
            length, width, height = other.size_m
            top = other.T_building_block[2, 3] + height / 2
            over = np.any((np.abs(local[:, 0]) <= length / 2) & (np.abs(local[:, 1]) <= width / 2))
            if over and top <= centre[2] + 1e-6:
                support_z = max(support_z, top)
        a_deg, _, _ = R_to_euler_zyx_deg(falling.T_building_block[:3, :3])
        return make_T(euler_zyx_deg_to_R(a_deg, 0.0, 0.0), [centre[0], centre[1], support_z + falling.size_m[2] / 2])
