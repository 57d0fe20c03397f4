"""The IFC models several test modules read unchanged, each imported once per test session.

The duplex alone takes seconds to triangulate on the shared cores, and the import, map, goal-point and
simulated-site tests all check it. What :func:`imported` returns is shared: its callers only read it.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from app.bim.building import Building
from app.bim.ifc import read_ifc


def imported(path: Path) -> Building:
    """``read_ifc(path)`` with its defaults, the first time the file is asked for (by any spelling of its
    path); the same Building after that."""
    return _read(Path(path).resolve())


@cache
def _read(path: Path) -> Building:
    return read_ifc(path)
