"""The live board: the latest event of each kind about each robot, run and checklist item.

Pure state kept by every API process from the live topic; REST polls read it without touching the database.
``version`` grows with every change, so a rendered snapshot can be cached until the next event.
"""

from __future__ import annotations

from typing import Any

from app.live.topics import EVENT_KEYS


def event_key(event: dict[str, Any]) -> tuple[str, tuple[Any, ...]] | None:
    """(type, ids) that the event replaces the latest value of; None for an unknown or incomplete event."""
    fields = EVENT_KEYS.get(str(event.get("type")))
    if fields is None or any(event.get(f) is None for f in fields):
        return None
    return str(event["type"]), tuple(event[f] for f in fields)


def matches(event: dict[str, Any], types: set[str] | None, robot_id: int | None) -> bool:
    """Whether a subscriber that asked for ``types`` (None: all) and ``robot_id`` (None: all) wants it."""
    if types is not None and event.get("type") not in types:
        return False
    return robot_id is None or event.get("robot_id") == robot_id


class LiveBoard:
    def __init__(self) -> None:
        self.latest: dict[tuple[str, tuple[Any, ...]], dict[str, Any]] = {}
        self.version = 0

    def apply(self, event: dict[str, Any]) -> bool:
        """Keep ``event`` as the latest of its kind unless an older one arrives late; whether it changed."""
        key = event_key(event)
        if key is None:
            return False
        current = self.latest.get(key)
        if current is not None and _order(current) > _order(event):
            return False
        self.latest[key] = event
        self.version += 1
        return True

    def robot(self, robot_id: int) -> dict[str, Any]:
        """Everything latest about one robot: ``pose`` (telemetry), ``tag_poses``, ``detection``."""
        view: dict[str, Any] = {"robot_id": robot_id}
        for kind, name in (("robot_pose", "pose"), ("tag_poses", "tag_poses"), ("detection", "detection")):
            view[name] = self.latest.get((kind, (robot_id,)))
        return view

    def snapshot(self) -> dict[str, Any]:
        """The whole board: per robot, per assembly run, per checklist item of a mission."""
        robots = sorted({ids[0] for (kind, ids) in self.latest if kind in ("robot_pose", "tag_poses", "detection")})
        return {
            "version": self.version,
            "robots": [self.robot(r) for r in robots],
            "runs": [e for (kind, _), e in sorted(self.latest.items(), key=_sort_key) if kind == "run_progress"],
            "items": [e for (kind, _), e in sorted(self.latest.items(), key=_sort_key) if kind == "item_status"],
        }


def _order(event: dict[str, Any]) -> tuple[float, float]:
    """Frame results order by sequence number, everything else by time stamp."""
    return float(event.get("seq", -1)), float(event.get("t_s", 0.0))


def _sort_key(item: tuple[tuple[str, tuple[Any, ...]], dict[str, Any]]) -> tuple[str, tuple[str, ...]]:
    (kind, ids), _ = item
    return kind, tuple(str(i) for i in ids)
