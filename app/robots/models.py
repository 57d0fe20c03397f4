"""Robots on a site: a KUKA arm that assembles, or a Scout that inspects."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import ForeignKey, String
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
