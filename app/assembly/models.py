"""Wall designs, building plans and their steps, and assembly runs that execute a plan.

A run stores ``last_completed_step`` (-1 before the first) so it resumes after any restart at the first step
not completed; ``AssemblyStepRecord`` keeps, per executed step, the command sent and the poses it used.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import ForeignKey, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.core.models import Base, CreatedAt, utcnow


class WallDesign(CreatedAt, Base):
    __tablename__ = "wall_designs"

    id: Mapped[int] = mapped_column(primary_key=True)
    site_id: Mapped[int | None] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    design: Mapped[dict[str, Any]]  # the design JSON as posted (docs/wall-design.md)
    layout: Mapped[dict[str, Any]] = mapped_column(default=dict)  # blocks, collisions, unsupported
    courses: Mapped[int] = mapped_column(default=0)


class Plan(CreatedAt, Base):
    __tablename__ = "plans"

    id: Mapped[int] = mapped_column(primary_key=True)
    wall_design_id: Mapped[int | None] = mapped_column(ForeignKey("wall_designs.id", ondelete="SET NULL"))
    name: Mapped[str] = mapped_column(String(200))
    source: Mapped[str] = mapped_column(String(20))  # generated | uploaded
    text: Mapped[str] = mapped_column(Text)


class PlanStep(Base):
    __tablename__ = "plan_steps"
    __table_args__ = (UniqueConstraint("plan_id", "index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id", ondelete="CASCADE"), index=True)
    index: Mapped[int]
    line: Mapped[int]  # line number in the plan text
    kind: Mapped[str] = mapped_column(String(10))  # gripper | goto | shift
    frame: Mapped[str | None] = mapped_column(String(100))
    values: Mapped[list[Any]]  # gripper: [0|1]; goto/shift: [x, y, z (mm), a, b, c (deg)]


class AssemblyRun(CreatedAt, Base):
    __tablename__ = "assembly_runs"

    id: Mapped[int] = mapped_column(primary_key=True)
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id", ondelete="RESTRICT"), index=True)
    robot_id: Mapped[int | None] = mapped_column(ForeignKey("robots.id", ondelete="SET NULL"), index=True)
    status: Mapped[str] = mapped_column(
        String(20), default="pending"
    )  # pending|running|paused|aborted|completed|failed
    last_completed_step: Mapped[int] = mapped_column(default=-1)
    error: Mapped[str | None] = mapped_column(String(4000))
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    # the achiever worker driving it, and its last heartbeat: a stale one (the worker died) may be taken over
    driver: Mapped[str | None] = mapped_column(String(200))
    heartbeat_at: Mapped[datetime | None]
    # the simulated site the embedded achiever builds on, as of the last completed step (sim.site_state's
    # site_snapshot): a restarted worker resumes on it; loaded only when asked for
    sim_world: Mapped[dict[str, Any] | None] = mapped_column(deferred=True)


class AssemblyStepRecord(Base):
    __tablename__ = "assembly_step_records"
    __table_args__ = (UniqueConstraint("run_id", "step_index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("assembly_runs.id", ondelete="CASCADE"), index=True)
    step_index: Mapped[int]
    command: Mapped[dict[str, Any]]  # what was sent to the gateway, in the robot base frame
    poses_used: Mapped[dict[str, Any]]  # frame name -> T_base_frame (4x4) and its age in seconds
    completed_at: Mapped[datetime] = mapped_column(default=utcnow)
