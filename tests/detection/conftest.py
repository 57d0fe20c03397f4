"""Fixtures of the detection tests: the shared PPE dataset, read where it lies."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.detection.dataset import SHARED_DATASET
from tests.conftest import shared_data


@pytest.fixture
def ppe_dataset() -> Path:
    """The shared PPE dataset: a skip without it, a failure under INSITU_REQUIRE_SERVICES=1."""
    shared_data(SHARED_DATASET / "data.yaml", "the shared PPE dataset")
    return SHARED_DATASET
