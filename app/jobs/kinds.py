"""The registry of job kinds.

A job kind pairs ``run`` (plain CPU work: parameters in, result dict out, with a progress callback taking
0..1; it runs in a worker thread and touches no database) with an optional ``store`` coroutine that writes
the result into the domain's tables in the same transaction that marks the job done, so a result is stored
exactly once even when a job is retried.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

Progress = Callable[[float], None]
RunFn = Callable[[dict[str, Any], Progress], dict[str, Any]]
StoreFn = Callable[[Any, Any, dict[str, Any]], Awaitable[None]]  # (session, job row, result)


@dataclass(frozen=True)
class JobKind:
    name: str
    run: RunFn
    store: StoreFn | None = None


JOB_KINDS: dict[str, JobKind] = {}


def register_job_kind(kind: JobKind) -> JobKind:
    """Make ``kind`` runnable by the job workers (domains call this at import)."""
    JOB_KINDS[kind.name] = kind
    return kind
