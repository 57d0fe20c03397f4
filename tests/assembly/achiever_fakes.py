"""Fakes for the plan achiever: a settable clock, a pose source, a gateway that completes commands."""

from __future__ import annotations

import numpy as np

from app.assembly import plan_format
from app.assembly.achiever import StampedPose
from app.geometry.transforms import T_from_xyzabc
from workers.gateway.control import MotionLimits


def parse(text: str) -> list:
    return plan_format.parse(text).steps


PAPER_PLAN_TEXT = """Gripper 0
Goto block0 0 0 500 0 0 0
Goto block0 -12 -10 -10 0 0 0
Gripper 1
Shift 0 0 500 0 0 0
Goto building 200.00 -300.00 500.00 -63.92 0.00 0.00
Goto building 200.00 -300.00 19.05 -63.92 0.00 0.00
Gripper 0
"""
PAPER_PLAN = parse(PAPER_PLAN_TEXT)

T_BASE_BLOCK0 = T_from_xyzabc([1.2, -0.6, 0.01], [35.0, 0.0, 0.0])
T_BASE_BUILDING = T_from_xyzabc([1.0, 0.5, 0.0], [-10.0, 0.0, 0.0])


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Poses:
    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self.poses: dict[str, StampedPose] = {}

    def see(self, frame: str, T: np.ndarray) -> None:
        self.poses[frame] = StampedPose(T, self.clock.t)

    def latest(self, frame: str) -> StampedPose | None:
        return self.poses.get(frame)


class Gateway:
    """Completes each command after ``cycles`` status polls; records what it was sent."""

    def __init__(self, cycles: int = 2) -> None:
        self.sent: list[tuple[str, object]] = []
        self.cycles = cycles
        self._polls: dict[int, int] = {}
        self.stop_next = False
        self.limits = MotionLimits(workspace_min_m=(-3, -3, -0.1), workspace_max_m=(3, 3, 2))

    def move_to(self, T_base_tcp, speed_m_s=None):
        self.limits.check_target(T_base_tcp, speed_m_s)
        self.sent.append(("move", T_base_tcp))
        return self._new()

    def set_gripper(self, closed):
        self.sent.append(("gripper", closed))
        return self._new()

    def _new(self) -> int:
        self._polls[len(self.sent)] = 0
        return len(self.sent)

    def status(self, command_id):
        if self.stop_next:
            self.stop_next = False
            return "stopped"
        self._polls[command_id] += 1
        return "done" if self._polls[command_id] >= self.cycles else "running"
