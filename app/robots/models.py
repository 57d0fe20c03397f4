"""Robots on a site: a KUKA arm that assembles, or a Scout that inspects."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import BigInteger, ForeignKey, String, UniqueConstraint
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
    frame_seq: Mapped[int] = mapped_column(BigInteger)  # the protocol's 0 .. 2^63 - 1 (protocol.MAX_SEQ)
    kind: Mapped[str] = mapped_column(String(20))  # pose | detect
    captured_at: Mapped[datetime]
    body: Mapped[dict[str, Any]]
    frame_path: Mapped[str | None] = mapped_column(String(1000))  # kept as evidence, when asked


class DeadLetter(CreatedAt, Base):
    """A frame whose handling failed ``frame_max_attempts`` times (``workers.frames``): kept with its last error
    and its envelope (not its image) for a person to look at, answered to the robot as a ``frame-failed``
    error, and acknowledged, so that it is never tried again and never holds up the robot's later frames."""

    __tablename__ = "dead_letters"

    id: Mapped[int] = mapped_column(primary_key=True)
    robot_id: Mapped[int] = mapped_column(ForeignKey("robots.id", ondelete="CASCADE"), index=True)
    stream: Mapped[str] = mapped_column(String(20))  # pose | detect
    frame_seq: Mapped[int] = mapped_column(BigInteger)
    attempts: Mapped[int]
    error: Mapped[str] = mapped_column(String(2000))
    meta: Mapped[dict[str, Any]]  # the frame's envelope: seq, capture time, header, camera, site, mission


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


class EstopEvent(CreatedAt, Base):
    """One press of a robot's emergency stop (``estop``) or its release (``release``), with who did it: the
    token (kept by name and role too, so the log outlives a deleted token) and when (``created_at``). The
    robot's latch is its latest event: stopped while that is an ``estop``. Events are only ever added."""

    __tablename__ = "estop_events"

    id: Mapped[int] = mapped_column(primary_key=True)
    robot_id: Mapped[int] = mapped_column(ForeignKey("robots.id", ondelete="CASCADE"), index=True)
    action: Mapped[str] = mapped_column(String(10))  # estop | release
    token_id: Mapped[int | None] = mapped_column(ForeignKey("api_tokens.id", ondelete="SET NULL"))
    token_name: Mapped[str] = mapped_column(String(200))
    role: Mapped[str] = mapped_column(String(20))
