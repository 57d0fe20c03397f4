"""Cameras: intrinsics (K, distortion) and extrinsics (``T_base_camera``), with calibration reports."""

from __future__ import annotations

from typing import Any

from sqlalchemy import ForeignKey, String
from sqlalchemy.orm import Mapped, mapped_column

from app.core.models import Base, CreatedAt


class CameraRecord(CreatedAt, Base):
    __tablename__ = "cameras"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    robot_id: Mapped[int | None] = mapped_column(ForeignKey("robots.id", ondelete="SET NULL"), index=True)
    width: Mapped[int]
    height: Mapped[int]
    K: Mapped[list[Any]]  # 3x3
    dist: Mapped[list[Any]]  # k1, k2, p1, p2, k3
    T_base_camera: Mapped[list[Any] | None]  # 4x4, metres; None until extrinsics are calibrated
    intrinsics_report: Mapped[dict[str, Any]] = mapped_column(default=dict)  # rms_px, std, images_used
    extrinsics_report: Mapped[dict[str, Any]] = mapped_column(default=dict)  # reprojection_rms_px, ...
