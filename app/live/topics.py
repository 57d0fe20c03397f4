"""Broker topics of live updates, and how any domain publishes one.

Every topic starts with the deployment's ``key_prefix``, so deployments (and tests) sharing one Redis do not
hear each other. ``robot`` carries what goes down one robot's stream (results, commands, errors); ``live``
carries dashboard events, each a dict with a ``type`` of :data:`EVENT_TYPES` and the ids it is about.
"""

from __future__ import annotations

import time
from typing import Any

from app.core.broker import Broker

# type -> the fields that identify what the event is about (its latest value replaces the previous one)
EVENT_KEYS: dict[str, tuple[str, ...]] = {
    "robot_pose": ("robot_id",),
    "tag_poses": ("robot_id",),
    "detection": ("robot_id",),
    "item_status": ("mission_id", "checklist_item_id"),
    "run_progress": ("run_id",),
    "mission_progress": ("mission_id",),
}
EVENT_TYPES = tuple(EVENT_KEYS)


def live_topic(prefix: str) -> str:
    return f"{prefix}live"


def robot_topic(prefix: str, robot_id: int) -> str:
    return f"{prefix}robot:{robot_id}"


async def publish_live(broker: Broker, prefix: str, event: dict[str, Any]) -> None:
    """Send one dashboard event (stamped with ``t_s``, UNIX seconds, when it has none)."""
    if event.get("type") not in EVENT_KEYS:
        raise ValueError(f"unknown live event type {event.get('type')!r}")
    await broker.publish(live_topic(prefix), {"t_s": time.time(), **event})
