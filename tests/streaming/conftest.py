"""Fixtures of the stream tests: a deployment per mode, tag frames with their truth."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from app.core.settings import Settings
from sim.robot_client import tag_wall_frames
from tests.streaming.stack import CAMERA, MODES, mode_settings


@pytest.fixture(scope="session")
def wall_frames() -> list[tuple[bytes, np.ndarray]]:
    """Six JPEG frames of the tag wall (1280 x 960) with each one's true ``T_camera_world``."""
    return tag_wall_frames(CAMERA, 6, seed=7)


@pytest.fixture(params=[pytest.param(m, marks=[pytest.mark.services] if m == "distributed" else []) for m in MODES])
def deployment(request: pytest.FixtureRequest, tmp_path: Path, migrated_template: Path) -> Iterator[Settings]:
    with mode_settings(  # models on a thread: a process per server would cost each test seconds
        request.param, tmp_path, migrated_template, frame_queue_per_robot=64, pose_processes=0, detect_processes=0
    ) as settings:
        yield settings
