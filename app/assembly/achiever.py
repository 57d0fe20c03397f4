"""The vision-based plan achiever of the first paper (section 3.4.2), as a pure state machine.

The loop, exactly as the paper states it: (1) read one plan step; (2) wait until every pose needed to
convert it is known and fresh; (3) convert it into a command in the robot base frame from the latest
poses (``Goto block3 ...`` with the latest ``T_base_block3``, ``Goto building ...`` with ``T_base_building``);
(4) send it to the robot gateway; (5) wait for the gateway to complete it; (6) repeat until the plan is
achieved. A command the gateway stops (emergency stop) or refuses for its state pauses the run: a human
resumes it, and the step is sent again.

:class:`PlanAchiever` never blocks and does no I/O of its own: each :meth:`PlanAchiever.tick` looks at the
pose source, the gateway and the clock it was given and moves the run on as far as it can. The process
shell (``workers/achiever.py``) or a simulation calls ``tick`` in a loop and stores what
:class:`RunState` says. Resuming is restarting: a new achiever on a stored run starts at the first step not
completed. Gripper commands are absolute (open/close, never toggle), so repeating the one in flight at a
crash is harmless, and the run refuses to pick a block its records say is already placed.

Steps are the plan format's instructions (``app.assembly.plan_format``: ``Gripper``, ``Goto``, ``Shift``),
in millimetres and degrees (KUKA A, B, C, Euler Z-Y'-X''); poses inside are metres.
``Goto FRAME x y z a b c`` puts the tool at ``T_base_FRAME @ T(x, y, z, a, b, c)``; ``Shift x y z a b c``
moves the tool from where the previous move left it by ``(x, y, z)`` along the axes of the last ``Goto``'s
frame (as that step measured it) and turns it by ``(a, b, c)`` about those axes, about the tool point.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from app.assembly.plan_format import Goto, Gripper, Instruction, Shift, line_pose, shifted_pose
from app.core.problems import ConflictError, InputError

BUILDING_FRAME = "building"


class RunStatus(StrEnum):
    pending = "pending"
    running = "running"
    paused = "paused"
    aborted = "aborted"
    completed = "completed"
    failed = "failed"


@dataclass(frozen=True)
class StampedPose:
    """A pose the pose worker measured: ``T_base_frame`` (metres) at simulated/robot time ``stamp_s``."""

    T_base_frame: np.ndarray
    stamp_s: float


class PoseSource(Protocol):
    """The latest measured pose of each frame (``building``, ``block3``, ...) in the robot base frame."""

    def latest(self, frame: str) -> StampedPose | None: ...


class Gateway(Protocol):
    """The robot gateway as the achiever uses it (``workers.gateway.kuka.KukaRsiGateway`` is one)."""

    def move_to(self, T_base_tcp: np.ndarray, speed_m_s: float | None = None) -> int: ...

    def set_gripper(self, closed: bool) -> int: ...

    def status(self, command_id: int) -> str: ...  # running | done | stopped


@dataclass(frozen=True)
class StepRecord:
    """What one completed step sent (``command``, robot base frame) and the poses it used (JSON-ready)."""

    step_index: int
    command: dict[str, Any]
    poses_used: dict[str, Any]


@dataclass
class RunState:
    """A run as it is stored: status, the last completed step (-1: none), the completed steps' records."""

    status: RunStatus = RunStatus.pending
    last_completed_step: int = -1
    records: list[StepRecord] = field(default_factory=list)
    error: str | None = None


@dataclass(frozen=True)
class AchieverConfig:
    """``max_pose_age_s``: the oldest pose a step may use (simulated/robot seconds);
    ``pose_after_step_start``: also require a pose measured after the step started waiting, so a block
    moved meanwhile is picked where it is now; ``speed_m_s``: tool speed asked of the gateway (None: its
    maximum); ``pose_timeout_s``: a step that has waited this long for a pose pauses the run, saying which
    frame was not seen and for how long (None: it waits)."""

    max_pose_age_s: float = 1.0
    pose_after_step_start: bool = False
    speed_m_s: float | None = None
    pose_timeout_s: float | None = None


def _as_list(T: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in T]


def placed_blocks(steps: Sequence[Instruction], last_completed_step: int) -> set[str]:
    """Blocks already placed by the completed steps: a block is placed when the gripper opens after it
    closed at that block (the last ``Goto`` to a frame other than ``building`` before the close)."""
    placed: set[str] = set()
    at: str | None = None
    held: str | None = None
    for step in steps[: last_completed_step + 1]:
        if isinstance(step, Goto):
            at = step.frame
        elif isinstance(step, Gripper):
            if step.closed:
                held = at if at != BUILDING_FRAME else None
            elif held is not None:
                placed.add(held)
                held = None
    return placed


@dataclass
class _InFlight:
    step_index: int
    command_id: int
    command: dict[str, Any]
    poses_used: dict[str, Any]


class PlanAchiever:
    """Achieves a plan one step at a time; see the module docstring."""

    def __init__(
        self,
        steps: Sequence[Instruction],
        run: RunState,
        poses: PoseSource,
        gateway: Gateway,
        now_s: Callable[[], float],
        config: AchieverConfig | None = None,
        on_step_completed: Callable[[RunState, StepRecord], None] | None = None,
        explain_stop: Callable[[int, dict[str, Any]], str] | None = None,
    ) -> None:
        """``explain_stop``: given a command the gateway stopped (its gateway id and the command), why ("" when
        it cannot tell): the shell that knows the robot (its axes and limits), or what the gateway said when it
        refused the command, says what the gateway's status does not."""
        self.steps = list(steps)
        self.run = run
        self.poses = poses
        self.gateway = gateway
        self.now_s = now_s
        self.config = config or AchieverConfig()
        self.on_step_completed = on_step_completed
        self.explain_stop = explain_stop
        self._in_flight: _InFlight | None = None
        self._waiting_since: float | None = None
        self.pose_wait_s = 0.0  # time spent in step 2 (waiting for vision), simulated/robot seconds
        self._placed = placed_blocks(self.steps, run.last_completed_step)

    @property
    def next_step_index(self) -> int:
        return self.run.last_completed_step + 1

    @property
    def waiting_since_s(self) -> float | None:
        """When the next step began waiting for its poses (None: it is not waiting)."""
        return self._waiting_since

    @property
    def done(self) -> bool:
        """True once the run is over (completed, failed or aborted)."""
        return self.run.status in (RunStatus.completed, RunStatus.failed, RunStatus.aborted)

    # ---- control --------------------------------------------------------------------------------------
    def start(self) -> None:
        """Start or resume a stored run (pending, running after a crash, or paused)."""
        if self.done:
            raise ConflictError(f"run is {self.run.status}")
        self.run.status = RunStatus.running
        self.run.error = None

    def pause(self) -> None:
        """Stop after the step in flight; :meth:`start` resumes."""
        if self.run.status != RunStatus.running:
            raise ConflictError(f"run is {self.run.status}, not running")
        self.run.status = RunStatus.paused

    def abort(self) -> None:
        """End the run; it never resumes (the step in flight is left to the gateway)."""
        if self.done:
            raise ConflictError(f"run is {self.run.status}")
        self.run.status = RunStatus.aborted
        self._in_flight = None

    # ---- the loop ----------------------------------------------------------------------------------
    def tick(self) -> RunStatus:
        """Move the run on as far as possible now, without waiting; returns its status. A tick that
        completes a step sends nothing more, so the shell can store the step before the next one starts."""
        if self._in_flight is not None:
            completed = self._check_in_flight()
            if completed or self._in_flight is not None:
                return self.run.status
        if self.run.status != RunStatus.running:
            return self.run.status
        index = self.next_step_index
        if index >= len(self.steps):
            self.run.status = RunStatus.completed
            return self.run.status
        step = self.steps[index]
        now = self.now_s()
        if self._waiting_since is None:
            self._waiting_since = now
        try:
            poses_used = self._poses_for(step, now)
            if poses_used is None:
                self._pause_when_unseen(index, step, now)
                return self.run.status
            self.pose_wait_s += now - self._waiting_since
            self._waiting_since = None
            self._send(index, step, poses_used)
        except InputError as exc:
            self._fail(f"step {index + 1}: {exc}")
        except ConflictError as exc:  # the gateway cannot take it now (emergency stop): wait for a human
            self.run.status = RunStatus.paused
            self.run.error = f"step {index + 1}: the gateway refused the command ({exc})"
        return self.run.status

    def _poses_for(self, step: Instruction, now: float) -> dict[str, StampedPose] | None:
        """Step 2: the poses this step needs, or None while one is missing or stale."""
        if not isinstance(step, Goto):
            return {}
        frame = step.frame
        if frame != BUILDING_FRAME and frame in self._placed:
            raise InputError.at("Plan step refused", f"{frame} is already placed; it is never picked again")
        pose = self.poses.latest(frame)
        if pose is None or now - pose.stamp_s > self.config.max_pose_age_s:
            return None
        started = now if self._waiting_since is None else self._waiting_since
        if self.config.pose_after_step_start and pose.stamp_s < started:
            return None
        return {frame: pose}

    def _pause_when_unseen(self, index: int, step: Instruction, now: float) -> None:
        """Pause the run once a step has waited ``pose_timeout_s`` for its frame, saying for how long the
        frame has not been seen (fresh enough)."""
        timeout = self.config.pose_timeout_s
        if timeout is None or self._waiting_since is None or now - self._waiting_since < timeout:
            return
        assert isinstance(step, Goto)
        pose = self.poses.latest(step.frame)
        seen = "never seen" if pose is None else f"last seen {now - pose.stamp_s:.1f} s ago"
        self.pose_wait_s += now - self._waiting_since
        self._waiting_since = None
        self.run.status = RunStatus.paused
        self.run.error = f"step {index + 1}: {step.frame} not seen for {timeout:.1f} s ({seen})"

    def _target(self, step: Goto | Shift, poses: dict[str, StampedPose]) -> np.ndarray:
        """Step 3: the tool pose in the robot base frame."""
        if isinstance(step, Goto):
            return poses[step.frame].T_base_frame @ line_pose(step)
        previous = next((r for r in reversed(self.run.records) if "T_base_tcp" in r.command), None)
        last_goto = next((r for r in reversed(self.run.records) if r.poses_used), None)
        if previous is None or last_goto is None:
            raise InputError.at("Plan step refused", "a Shift needs a Goto before it")
        (used,) = last_goto.poses_used.values()
        return shifted_pose(np.asarray(used["T_base_frame"])[:3, :3], np.asarray(previous.command["T_base_tcp"]), step)

    def _send(self, index: int, step: Instruction, poses: dict[str, StampedPose]) -> None:
        """Step 4: send the command to the gateway."""
        if isinstance(step, Gripper):
            closed = step.closed
            command: dict[str, Any] = {"kind": "gripper", "closed": closed}
            command_id = self.gateway.set_gripper(closed)
        else:
            T = self._target(step, poses)
            command = {"kind": "move", "T_base_tcp": _as_list(T)}
            command_id = self.gateway.move_to(T, self.config.speed_m_s)
        now = self.now_s()
        used = {f: {"T_base_frame": _as_list(p.T_base_frame), "age_s": now - p.stamp_s} for f, p in poses.items()}
        self._in_flight = _InFlight(index, command_id, command, used)

    def _check_in_flight(self) -> bool:
        """Step 5: record the step once the gateway completed it (True when it just did)."""
        flight = self._in_flight
        assert flight is not None
        status = str(self.gateway.status(flight.command_id))
        if status == "running":
            return False
        self._in_flight = None
        if status != "done":
            if self.run.status == RunStatus.running:
                why = self.explain_stop(flight.command_id, flight.command) if self.explain_stop is not None else ""
                self.run.status = RunStatus.paused
                self.run.error = f"step {flight.step_index + 1}: the gateway stopped the command ({status})"
                self.run.error += f": {why}" if why else ""
            return False
        record = StepRecord(flight.step_index, flight.command, flight.poses_used)
        self.run.records.append(record)
        self.run.last_completed_step = flight.step_index
        self._placed = placed_blocks(self.steps, flight.step_index)
        if self.on_step_completed is not None:
            self.on_step_completed(self.run, record)
        return True

    def _fail(self, message: str) -> None:
        self.run.status = RunStatus.failed
        self.run.error = message
