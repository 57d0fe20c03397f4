"""Inspection missions and what they found.

A detection carries a ``dedupe_key`` (mission, robot, frame sequence, detection index) that is unique, so a
frame redelivered after a worker died never stores the same detection twice.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import BigInteger, ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.core.models import Base, CreatedAt, utcnow


class InspectionMission(CreatedAt, Base):
    """A checklist inspected by a Scout. The mission runner (``workers.mission``) claims it (``driver``,
    ``heartbeat_at``: the lease, as assembly runs have), stores its goal plan once, and after every goal the
    goals done (``goals_done``) with the items' statuses, so a restarted runner goes on at the next goal."""

    __tablename__ = "inspection_missions"

    id: Mapped[int] = mapped_column(primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    checklist_id: Mapped[int | None] = mapped_column(ForeignKey("checklists.id", ondelete="SET NULL"), index=True)
    bim_model_id: Mapped[int | None] = mapped_column(ForeignKey("bim_models.id", ondelete="SET NULL"))
    robot_id: Mapped[int | None] = mapped_column(ForeignKey("robots.id", ondelete="SET NULL"))
    name: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(20), default="pending")  # MISSION_STATUSES
    goal_plan: Mapped[dict[str, Any] | None]  # app.bim.goals.GoalPlan.to_json(), once planned
    goals_done: Mapped[int] = mapped_column(default=0)
    error: Mapped[str | None] = mapped_column(String(2000))
    started_at: Mapped[datetime | None]
    ended_at: Mapped[datetime | None]
    driver: Mapped[str | None] = mapped_column(String(200))
    heartbeat_at: Mapped[datetime | None]


class Detection(CreatedAt, Base):
    __tablename__ = "detections"

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int | None] = mapped_column(ForeignKey("inspection_missions.id", ondelete="CASCADE"), index=True)
    robot_id: Mapped[int | None] = mapped_column(ForeignKey("robots.id", ondelete="SET NULL"), index=True)
    checklist_item_id: Mapped[int | None] = mapped_column(ForeignKey("checklist_items.id", ondelete="SET NULL"))
    frame_seq: Mapped[int] = mapped_column(BigInteger)  # the protocol's 0 .. 2^63 - 1
    class_name: Mapped[str] = mapped_column(String(80))
    confidence: Mapped[float]
    box_px: Mapped[list[Any]]  # x1, y1, x2, y2
    position_building_m: Mapped[list[Any] | None]
    dedupe_key: Mapped[str] = mapped_column(String(200), unique=True)


class ItemStatus(Base):
    """One checklist item's status on a mission: ``pending`` until its goal is visited, then its verdict
    (``app.inspection.verdicts.ITEM_STATUSES``); ``evidence`` is its report line
    (``app.inspection.report.ItemReport`` as JSON) once decided."""

    __tablename__ = "item_statuses"
    __table_args__ = (UniqueConstraint("mission_id", "checklist_item_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("inspection_missions.id", ondelete="CASCADE"))
    checklist_item_id: Mapped[int] = mapped_column(ForeignKey("checklist_items.id", ondelete="CASCADE"))
    status: Mapped[str] = mapped_column(String(20), default="pending")
    evidence: Mapped[dict[str, Any]] = mapped_column(default=dict)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class Report(CreatedAt, Base):
    """A finished mission's report: ``body`` is ``app.inspection.report.MissionReport.to_json()``."""

    __tablename__ = "reports"

    id: Mapped[int] = mapped_column(primary_key=True)
    mission_id: Mapped[int] = mapped_column(ForeignKey("inspection_missions.id", ondelete="CASCADE"), index=True)
    body: Mapped[dict[str, Any]]
