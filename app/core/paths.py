"""Where the project finds what it does not ship: the shared data beside the repository (``../shared``)."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def shared_dir() -> Path:
    """``INSITU_SHARED_DIR`` if set, else ``shared/`` beside the repository root."""
    return Path(os.environ.get("INSITU_SHARED_DIR") or REPO_ROOT.parent / "shared")
