"""Assembly runs as stored: what pause, resume and abort do, and how stored rows become achiever state.

A run is created ``pending``; the achiever worker starts it (``running``) and records every completed
step. Supervisors pause (a run stops after the step in flight), resume and abort it; ``completed`` and
``failed`` are set by the achiever. Plan steps are stored as ``PlanStep`` rows (``kind``, ``frame``,
``values``: mm and degrees) and turn back into the plan format's instructions here. Every change of a run is
also told to dashboards as a ``run_progress`` live event (:func:`progress_event`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from app.assembly.achiever import RunState, RunStatus, StepRecord, placed_blocks
from app.assembly.plan_format import Goto, Gripper, Instruction, Shift, emit_instruction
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


# what happened to a run, as a run_progress event says it
PROGRESS_CHANGES = ("started", "step_done", "paused", "resumed", "aborted", "completed", "failed")
_CHANGE_OF_ACTION = {"pause": "paused", "resume": "resumed", "abort": "aborted"}


def change_of_action(action: str) -> str:
    """The progress change a supervisor's ``action`` (pause, resume, abort) makes."""
    return _CHANGE_OF_ACTION[action]


def progress_event(
    run_id: int,
    robot_id: int | None,
    change: str,
    status: str,
    steps: Sequence[Instruction],
    last_completed_step: int,
    error: str | None = None,
) -> dict[str, Any]:
    """The ``run_progress`` live event of a run after ``change``: its status, steps done of ``steps`` (the
    plan's instructions), blocks placed so far, and the last completed step (index and plan text)."""
    if change not in PROGRESS_CHANGES:
        raise ValueError(f"unknown run progress change {change!r}")
    last = None
    if 0 <= last_completed_step < len(steps):
        last = {"index": last_completed_step, "text": emit_instruction(steps[last_completed_step])}
    return {
        "type": "run_progress",
        "run_id": run_id,
        "robot_id": robot_id,
        "change": change,
        "status": str(status),
        "last_completed_step": last_completed_step,
        "step_count": len(steps),
        "blocks_placed": len(placed_blocks(steps, last_completed_step)),
        "step": last,
        "error": error,
    }
