"""API types of jobs."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from app.core.schemas import OrmModel


class JobOut(OrmModel):
    id: int
    kind: str
    status: str
    progress: float
    params: dict[str, Any]
    result: dict[str, Any] | None
    error: str | None
    attempts: int
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
