"""Assembly runs as stored: what pause, resume and abort do, and how stored rows become achiever state.

A run is created ``pending``; the achiever worker starts it (``running``) and records every completed
step. Supervisors pause (a run stops after the step in flight), resume and abort it; ``completed`` and
``failed`` are set by the achiever. Plan steps are stored as ``PlanStep`` rows (``kind``, ``frame``,
``values``: mm and degrees) and turn back into the plan format's instructions here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from app.assembly.achiever import RunState, RunStatus, StepRecord
from app.assembly.plan_format import Goto, Gripper, Instruction, Shift
from app.core.problems import ConflictError

# action -> (statuses it applies to, status it sets)
TRANSITIONS: dict[str, tuple[frozenset[RunStatus], RunStatus]] = {
    "pause": (frozenset({RunStatus.pending, RunStatus.running}), RunStatus.paused),
    "resume": (frozenset({RunStatus.paused}), RunStatus.running),
    "abort": (frozenset({RunStatus.pending, RunStatus.running, RunStatus.paused}), RunStatus.aborted),
}


def after_action(status: str, action: str) -> RunStatus:
    """The status a run in ``status`` gets from ``action``; :class:`ConflictError` when it cannot."""
    allowed, result = TRANSITIONS[action]
    if RunStatus(status) not in allowed:
        raise ConflictError(f"cannot {action} a run that is {status}")
    return result


def current_step(status: str, last_completed_step: int, step_count: int) -> int | None:
    """The index of the step the run is at or will do next; None once it is over or done."""
    if RunStatus(status) in (RunStatus.completed, RunStatus.aborted) or last_completed_step + 1 >= step_count:
        return None
    return last_completed_step + 1


def instruction(kind: str, frame: str | None, values: Sequence[float]) -> Instruction:
    """The plan instruction of a stored ``PlanStep`` row."""
    if kind == "gripper":
        return Gripper(bool(int(values[0])))
    xyz = (float(values[0]), float(values[1]), float(values[2]))
    abc = (float(values[3]), float(values[4]), float(values[5]))
    return Goto(str(frame), xyz, abc) if kind == "goto" else Shift(xyz, abc)


def run_state(
    status: str, last_completed_step: int, error: str | None, records: Sequence[tuple[int, dict, dict]]
) -> RunState:
    """The achiever's state of a stored run; ``records`` are ``(step_index, command, poses_used)`` rows
    in step order."""
    return RunState(
        RunStatus(status),
        last_completed_step,
        [StepRecord(i, command, poses) for i, command, poses in records],
        error,
    )


def record_row(record: StepRecord) -> dict[str, Any]:
    """The column values of one ``AssemblyStepRecord``."""
    return {"step_index": record.step_index, "command": record.command, "poses_used": record.poses_used}
