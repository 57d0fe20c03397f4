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


class RobotCommand(CreatedAt, Base):
    """A command for a robot (a ``protocol.Command`` body), kept so that it reaches a robot that is offline
    when it is given: ``queued`` until the robot's stream carries it, ``sent`` until the robot acknowledges
    it (sent again after a reconnection), ``acked``; ``expired`` once ``expires_at`` passed before the
    robot acknowledged it, or when a later stop voided it. An expired command is never sent."""

    __tablename__ = "robot_commands"

    id: Mapped[int] = mapped_column(primary_key=True)
    robot_id: Mapped[int] = mapped_column(ForeignKey("robots.id", ondelete="CASCADE"), index=True)
    body: Mapped[dict[str, Any]]
    status: Mapped[str] = mapped_column(String(10))  # queued | sent | acked | expired
    expires_at: Mapped[datetime]
    sent_at: Mapped[datetime | None]
    acked_at: Mapped[datetime | None]
