"""Sites and surveyed markers.

A surveyed marker is a tag bundle fixed on site whose pose in the building frame, ``T_building_marker``, was
measured (e.g. by a total station); seeing it gives the robot ``T_building_base`` (first paper, eq. 3).
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.core.models import Base, CreatedAt


class Site(CreatedAt, Base):
    __tablename__ = "sites"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    description: Mapped[str] = mapped_column(String(2000), default="")


class SurveyedMarker(CreatedAt, Base):
    __tablename__ = "surveyed_markers"
    __table_args__ = (UniqueConstraint("site_id", "name"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    bundle: Mapped[dict[str, Any]]  # tag bundle JSON (CONVENTIONS.md)
    T_building_marker: Mapped[list[Any]]  # 4x4, metres
    position_sigma_m: Mapped[float] = mapped_column(default=0.001)  # survey uncertainty, 1 sigma
