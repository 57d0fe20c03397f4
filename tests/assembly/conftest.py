"""Designs shared by the assembly tests: the paper's curved wall and small variations of it."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "curved-wall.json"


@pytest.fixture
def paper_wall() -> dict:
    """``examples/curved-wall.json``: a 1.5 m arc of radius 2 m about the building origin, 3 courses."""
    return copy.deepcopy(json.loads(EXAMPLE.read_text()))
