"""The broker topics and messages of the robot gateway: commands in, state out, emergency stop.

The gateway (``workers.gateway``) is the only process that talks to a robot; everything else reaches it
through three broker topics per robot, each under the deployment's ``key_prefix``:

- ``gateway.<robot_id>.commands``: what the plan achiever asks, ``{"command_id", "kind": "move",
  "T_base_tcp": 4x4 (metres, robot base frame), "speed_m_s"}`` or ``{"command_id", "kind": "gripper",
  "closed"}``. The sender picks the id (unique per robot).
- ``gateway.<robot_id>.status``: the gateway's state, sent after every command or control message and
  every heartbeat: ``{"commands": {"<id>": "running" | "done" | "stopped"}, "errors": {"<id>": why it
  was refused}, "estopped", "T_base_tcp" (the robot's last reported tool pose, or null), "stamp_s"}``.
  The status of the last :data:`STATUS_HISTORY` commands travels in each message, so a lost message
  is made good by the next one.
- ``gateway.<robot_id>.control``: ``{"action": "estop"}`` holds the robot where it is and stops the
  command in flight; ``{"action": "release"}`` lets it accept commands again. Sent by the API on a
  human's request, with the ``event_id`` of the latch event it carries (``app.robots.estop_latch``): a
  gateway obeys the newest event it knows of, from this topic or from the stored latch.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

ESTOP = "estop"
RELEASE = "release"
CONTROL_ACTIONS = (ESTOP, RELEASE)
STATUS_HISTORY = 64
"""How many of its latest commands the gateway reports in each status message."""


def commands_topic(prefix: str, robot_id: int) -> str:
    return f"{prefix}gateway.{robot_id}.commands"


def status_topic(prefix: str, robot_id: int) -> str:
    return f"{prefix}gateway.{robot_id}.status"


def control_topic(prefix: str, robot_id: int) -> str:
    return f"{prefix}gateway.{robot_id}.control"


def _matrix(T: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T, dtype=float)]


def move_command(command_id: int, T_base_tcp: np.ndarray, speed_m_s: float | None) -> dict[str, Any]:
    """A move of the tool to ``T_base_tcp`` (metres, robot base frame) at ``speed_m_s`` (None: the
    gateway's maximum)."""
    return {"command_id": command_id, "kind": "move", "T_base_tcp": _matrix(T_base_tcp), "speed_m_s": speed_m_s}


def gripper_command(command_id: int, closed: bool) -> dict[str, Any]:
    """Close (True) or open the gripper."""
    return {"command_id": command_id, "kind": "gripper", "closed": bool(closed)}


def control_message(action: str, event_id: int | None = None) -> dict[str, Any]:
    """An emergency stop (``estop``) or its release (``release``); ``event_id``: the latch event it carries
    (None: obeyed as it comes)."""
    if action not in CONTROL_ACTIONS:
        raise ValueError(f"unknown gateway control action {action!r}")
    return {"action": action} if event_id is None else {"action": action, "event_id": int(event_id)}


def state_message(
    commands: dict[int, str], errors: dict[int, str], estopped: bool, T_base_tcp: np.ndarray | None
) -> dict[str, Any]:
    """The gateway's state as it publishes it (the latest :data:`STATUS_HISTORY` commands)."""
    latest = list(commands)[-STATUS_HISTORY:]  # in the order they were sent
    return {
        "commands": {str(i): commands[i] for i in latest},
        "errors": {str(i): errors[i] for i in latest if i in errors},
        "estopped": bool(estopped),
        "T_base_tcp": None if T_base_tcp is None else _matrix(T_base_tcp),
        "stamp_s": time.time(),
    }
