"""API types of sites and surveyed markers."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import Field

from app.core.schemas import ApiModel, FiniteFloat, OrmModel, Pose4x4


class SiteCreate(ApiModel):
    name: str = Field(min_length=1, max_length=200)
    description: str = Field("", max_length=2000)


class SiteOut(OrmModel):
    id: int
    name: str
    description: str
    created_at: datetime


class MarkerCreate(ApiModel):
    name: str = Field(min_length=1, max_length=200)
    bundle: dict[str, Any] = Field(description="Tag bundle JSON: name, family, tags[{id, size_m, T_bundle_tag}]")
    T_building_marker: Pose4x4
    position_sigma_m: FiniteFloat = Field(0.001, gt=0, le=1.0, description="Survey uncertainty, 1 sigma, metres")


class MarkerOut(OrmModel):
    id: int
    site_id: int
    name: str
    bundle: dict[str, Any]
    T_building_marker: list[list[float]]
    position_sigma_m: float
    created_at: datetime
