"""Uploaded IFC models, the components their import found, and the checklists a supervisor posts.

A model is one IFC file on one site, stored under the data dir by its sha256 (the same file twice on a site is
one model). Its import runs as a job (``bim_import``); where it stands (queued, importing, failed with the error)
is the job's, and once the job's finishing transaction stored the summary and every component, ``imported_at``
is set. A checklist names components of one model and, per item, what to inspect it for; the inspection tables
(detections, item statuses) refer to its items.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import BigInteger, ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.core.models import Base, CreatedAt

GUID_LENGTH = 64  # IFC GlobalIds are 22 characters; hostile files are cut to this
NAME_LENGTH = 500
CLASS_LENGTH = 80
STOREY_LENGTH = 200


class BimModel(CreatedAt, Base):
    __tablename__ = "bim_models"
    __table_args__ = (UniqueConstraint("site_id", "sha256"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    filename: Mapped[str] = mapped_column(String(500))  # as uploaded
    sha256: Mapped[str] = mapped_column(String(64))  # of the file, which lies under <data dir>/bim/<sha256>/
    size_bytes: Mapped[int] = mapped_column(BigInteger)
    ifc_schema: Mapped[str | None] = mapped_column(String(40))  # IFC2X3, IFC4, ... once imported
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))  # the latest import
    summary: Mapped[dict[str, Any]] = mapped_column(default=dict)  # unit, storeys, counts per class, warnings
    imported_at: Mapped[datetime | None]


class BimComponent(Base):
    """One IFC element with geometry, as the import measured it in the building frame (metres).

    Every element has its oriented bounding box and footprint; doors, windows and wall-mounted items also have
    ``position`` (footprint centre at the bottom of the geometry), width, height, depth and the horizontal
    ``normal`` of the face a robot looks at.
    """

    __tablename__ = "bim_components"
    __table_args__ = (UniqueConstraint("bim_model_id", "guid"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    bim_model_id: Mapped[int] = mapped_column(ForeignKey("bim_models.id", ondelete="CASCADE"))
    guid: Mapped[str] = mapped_column(String(GUID_LENGTH))  # IFC GlobalId
    ifc_class: Mapped[str] = mapped_column(String(CLASS_LENGTH))  # is_a(), e.g. IfcWallStandardCase
    name: Mapped[str] = mapped_column(String(NAME_LENGTH), default="")
    type_name: Mapped[str | None] = mapped_column(String(NAME_LENGTH))
    storey: Mapped[str | None] = mapped_column(String(STOREY_LENGTH))  # from the spatial structure
    obb: Mapped[dict[str, Any]]  # upright: {"centre_m": [x, y, z], "R": 3x3 (columns: axes), "half_extents_m"}
    footprint: Mapped[list[Any]]  # polygons, each its outer ring [[x, y], ...], metres, building frame
    position: Mapped[list[Any] | None]  # [x, y, z] metres
    width_m: Mapped[float | None]
    height_m: Mapped[float | None]
    depth_m: Mapped[float | None]
    normal: Mapped[list[Any] | None]  # [nx, ny, 0]
    host_guid: Mapped[str | None] = mapped_column(String(GUID_LENGTH))  # the wall it sits in or on


class Checklist(CreatedAt, Base):
    """Components of one BIM model a supervisor wants inspected."""

    __tablename__ = "checklists"

    id: Mapped[int] = mapped_column(primary_key=True)
    site_id: Mapped[int] = mapped_column(ForeignKey("sites.id", ondelete="CASCADE"), index=True)
    bim_model_id: Mapped[int] = mapped_column(ForeignKey("bim_models.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))


class ChecklistItem(Base):
    """One component of a checklist and what to inspect it for (the second paper's tasks)."""

    __tablename__ = "checklist_items"
    __table_args__ = (UniqueConstraint("checklist_id", "component_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    checklist_id: Mapped[int] = mapped_column(ForeignKey("checklists.id", ondelete="CASCADE"))
    component_id: Mapped[int] = mapped_column(ForeignKey("bim_components.id", ondelete="CASCADE"), index=True)
    inspect_for: Mapped[list[Any]]  # ["installation", "materials", ...]
