"""Jobs: a unit of background work with its parameters, progress and result."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import String
from sqlalchemy.orm import Mapped, mapped_column

from app.core.models import Base, CreatedAt


class Job(CreatedAt, Base):
    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(80), index=True)
    status: Mapped[str] = mapped_column(String(20), default="queued", index=True)  # queued|running|succeeded|failed
    progress: Mapped[float] = mapped_column(default=0.0)  # 0..1
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    result: Mapped[dict[str, Any] | None]
    error: Mapped[str | None] = mapped_column(String(4000))
    attempts: Mapped[int] = mapped_column(default=0)
    worker: Mapped[str | None] = mapped_column(String(200))  # who holds it while running
    heartbeat_at: Mapped[datetime | None]  # a running job whose heartbeat is stale is taken over
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
