"""Uploaded IFC models, their parse status, and the components a supervisor may inspect."""

from __future__ import annotations

from typing import Any

from sqlalchemy import ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.core.models import Base, CreatedAt


class BimModel(CreatedAt, Base):
    __tablename__ = "bim_models"

    id: Mapped[int] = mapped_column(primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    filename: Mapped[str] = mapped_column(String(500))
    file_path: Mapped[str] = mapped_column(String(1000))
    sha256: Mapped[str] = mapped_column(String(64))
    ifc_schema: Mapped[str | None] = mapped_column(String(40))
    status: Mapped[str] = mapped_column(String(20), default="uploaded")  # uploaded|parsing|parsed|failed
    error: Mapped[str | None] = mapped_column(String(4000))
    summary: Mapped[dict[str, Any]] = mapped_column(default=dict)  # storeys, counts per class, unit


class ChecklistItem(CreatedAt, Base):
    """A BIM component that can be inspected (a wall, a door, a window...)."""

    __tablename__ = "checklist_items"
    __table_args__ = (UniqueConstraint("bim_model_id", "global_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    bim_model_id: Mapped[int] = mapped_column(ForeignKey("bim_models.id", ondelete="CASCADE"), index=True)
    global_id: Mapped[str] = mapped_column(String(64))  # IFC GlobalId
    ifc_class: Mapped[str] = mapped_column(String(80))
    name: Mapped[str] = mapped_column(String(500), default="")
    storey: Mapped[str | None] = mapped_column(String(200))
    geometry: Mapped[dict[str, Any]] = mapped_column(default=dict)  # bounds in the building frame, metres
