"""An estimator that dies on the poison frame (``tests/streaming/test_crash_loop.py``): a module of its own,
light to import, since the estimator process imports it by name to run it."""

from __future__ import annotations

import os
import signal

import workers.pose

POISON_CAPTURED_AT_S = 1234.5  # the poison frame's capture time (1970): how the estimator process knows it


def estimate_or_die(job: workers.pose.EstimateJob) -> dict:
    """The pose estimate, except that the poison frame kills the estimator process it runs in (SIGKILL)."""
    if job.captured_at_s == POISON_CAPTURED_AT_S:
        os.kill(os.getpid(), signal.SIGKILL)
    return workers.pose.estimate(job)
