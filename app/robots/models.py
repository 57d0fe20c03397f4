"""Robots on a site: a KUKA arm that assembles, or a Scout that inspects."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.core.models import Base, CreatedAt


class Robot(CreatedAt, Base):
    __tablename__ = "robots"

    id: Mapped[int] = mapped_column(primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    kind: Mapped[str] = mapped_column(String(10))  # kuka | scout
    last_seen_at: Mapped[datetime | None]
    state: Mapped[dict[str, Any]] = mapped_column(default=dict)  # last telemetry: pose, battery, ...


class FrameResult(CreatedAt, Base):
    """What a worker computed from one robot frame (tag poses, detections summary), stored exactly once:
    ``(robot_id, frame_seq, kind)`` is unique, so a frame redelivered after a worker died is not stored twice."""

    __tablename__ = "frame_results"
    __table_args__ = (UniqueConstraint("robot_id", "frame_seq", "kind"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    robot_id: Mapped[int] = mapped_column(ForeignKey("robots.id", ondelete="CASCADE"), index=True)
    frame_seq: Mapped[int]
    kind: Mapped[str] = mapped_column(String(20))  # pose | detect
    captured_at: Mapped[datetime]
    body: Mapped[dict[str, Any]]
    frame_path: Mapped[str | None] = mapped_column(String(1000))  # kept as evidence, when asked
