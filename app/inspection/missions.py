"""Inspection missions as stored: their statuses, what pause, resume and abort do, and their live events.

A mission is created ``pending``; the mission runner (``workers.mission``) claims it (``running``), visits its
goals leg by leg (a leg: one region of one storey, where the Scout is set down) and ends it ``completed`` (its
report stored) or ``failed``. Supervisors pause it (the runner stops after the goal in flight: the Scout's
gateway holds the drive), resume and abort it. A real Scout is carried to each next leg by an operator: the
mission is ``awaiting_placement`` until it is resumed. Every change is told to dashboards as a
``mission_progress`` live event (with the leg the runner is on), and every item decided as an ``item_status``
one.
"""

from __future__ import annotations

from typing import Any

from app.core.problems import ConflictError

MISSION_STATUSES = ("pending", "running", "paused", "awaiting_placement", "completed", "aborted", "failed")
OVER = frozenset({"completed", "aborted", "failed"})

# action -> (statuses it applies to, status it sets)
TRANSITIONS: dict[str, tuple[frozenset[str], str]] = {
    "pause": (frozenset({"pending", "running"}), "paused"),
    "resume": (frozenset({"paused", "awaiting_placement"}), "running"),  # resumed once placed: set down
    "abort": (frozenset({"pending", "running", "paused", "awaiting_placement"}), "aborted"),
}
PROGRESS_CHANGES = (
    "planned", "started", "leg_started", "awaiting_placement", "goal_done", "paused", "resumed", "aborted",
    "completed", "failed",
)  # fmt: skip
_CHANGE_OF_ACTION = {"pause": "paused", "resume": "resumed", "abort": "aborted"}


def after_action(status: str, action: str) -> str:
    """The status a mission in ``status`` gets from ``action``; :class:`ConflictError` when it cannot."""
    allowed, result = TRANSITIONS[action]
    if status not in allowed:
        raise ConflictError(f"cannot {action} a mission that is {status}")
    return result


def change_of_action(action: str) -> str:
    return _CHANGE_OF_ACTION[action]


def progress_event(
    mission_id: int,
    robot_id: int | None,
    change: str,
    status: str,
    goals_done: int,
    goal_count: int | None,
    counts: dict[str, int],
    error: str | None = None,
    leg: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``mission_progress`` live event after ``change``: status, goals done of the plan's (over all its
    legs), how many items have each status so far, and the leg the runner is on (:func:`leg_of`: None
    when the event is the API's, or before the plan)."""
    if change not in PROGRESS_CHANGES:
        raise ValueError(f"unknown mission progress change {change!r}")
    return {
        "type": "mission_progress",
        "mission_id": mission_id,
        "robot_id": robot_id,
        "change": change,
        "status": status,
        "goals_done": goals_done,
        "goal_count": goal_count,
        "items_by_status": dict(counts),
        "error": error,
        "leg": leg,
    }


def leg_of(plan: dict[str, Any] | None, goals_done: int) -> dict[str, Any] | None:
    """The leg of a stored goal plan (``workers.mission``'s) that the mission is on after ``goals_done``
    goals (its first leg with a goal not done; the last once all are), with its ``index`` among the plan's
    legs and their count ``of``; None without a plan."""
    if not plan or not plan.get("legs"):
        return None
    legs = plan["legs"]
    index = next((k for k, leg in enumerate(legs) if leg["first_goal"] + leg["goals"] > goals_done), len(legs) - 1)
    return {**legs[index], "index": index, "of": len(legs)}


def item_status_event(mission_id: int, checklist_item_id: int, guid: str, line: dict[str, Any]) -> dict[str, Any]:
    """The ``item_status`` live event of one item decided: its status, confidence, position and error (the
    report line without its images)."""
    return {
        "type": "item_status",
        "mission_id": mission_id,
        "checklist_item_id": checklist_item_id,
        "guid": guid,
        "status": line["status"],
        "confidence": line.get("confidence"),
        "position_building_m": line.get("position_building_m"),
        "localisation_error_m": line.get("localisation_error_m"),
        "reason": line.get("reason"),
    }
