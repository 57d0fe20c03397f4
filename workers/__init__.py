"""Worker processes. Each worker is a coroutine taking the ServiceContext; ``WORKERS`` names them for
``insitu worker NAME`` (distributed mode) and for the embedded default, which runs them all in the API process.
"""

from __future__ import annotations

import importlib
from collections.abc import Awaitable, Callable

from app.core.context import ServiceContext

WorkerFn = Callable[[ServiceContext], Awaitable[None]]

# name -> "module:function"
WORKERS: dict[str, str] = {
    "jobs": "workers.jobs:run",
    "pose": "workers.pose:run",
    "detect": "workers.detect:run",
    "achiever": "workers.achiever:run",
    "mission": "workers.mission:run",
    "gateway": "workers.gateway.worker:run",
}


def load_worker(name: str) -> WorkerFn:
    module, _, function = WORKERS[name].partition(":")
    return getattr(importlib.import_module(module), function)
