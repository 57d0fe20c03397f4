"""The simulated KR C4's RSI clock on the wall: cycle intervals and the timeout against a silent sensor.

    python -m bench.rsi_clock [--cycle-ms 4|12] [--late-replies 100] --json

Runs the simulated controller in real time (time scale 1) against a UDP socket that never answers and
measures, from the arrival times of its ``<Rob>`` datagrams, the intervals between cycles (mean, p99, max)
and the wall time from its first datagram to RSI stopping after ``late-replies`` missed replies in a row;
a KR C4 takes exactly ``late-replies`` cycles (1.2 s for 100 at 12 ms). Wall-clock numbers depend on the
host; ``tests/robots/test_rsi_clock.py`` checks the same logic on a simulated clock.
"""

from __future__ import annotations

import argparse
import json
import socket
import time

import numpy as np

from app.geometry.transforms import T_from_xyzabc
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from sim.kuka import ControllerConfig, SimulatedKukaController
from sim.world import SimClock


def measure(cycle_s: float, late_replies: int) -> dict[str, float]:
    """Cycle intervals and time to the timeout of one real-time session with a silent sensor."""
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    silent.settimeout(2.0)
    q0 = KR_ARM.ik(T_from_xyzabc([1.5, 0.0, 0.8], [0.0, 0.0, 0.0]) @ np.linalg.inv(KR_GRIPPER.T_flange_tcp))
    config = ControllerConfig(cycle_s=cycle_s, max_late_replies=late_replies)
    controller = SimulatedKukaController(
        KR_ARM, KR_GRIPPER.T_flange_tcp, q0, silent.getsockname(), SimClock(1.0), config
    )
    arrivals = []
    try:
        controller.start()
        while len(arrivals) < late_replies:
            silent.recv(65536)
            arrivals.append(time.monotonic())
        while controller.fault is None:
            time.sleep(0.0005)
        stopped = time.monotonic()
    finally:
        controller.close()
        silent.close()
    gaps_ms = np.diff(arrivals) * 1000.0
    return {
        "cycle_ms": cycle_s * 1000.0,
        "interval_mean_ms": float(gaps_ms.mean()),
        "interval_p99_ms": float(np.percentile(gaps_ms, 99)),
        "interval_max_ms": float(gaps_ms.max()),
        "timeout_s": stopped - arrivals[0],
        "kr_c4_timeout_s": late_replies * cycle_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycle-ms", type=int, choices=(4, 12), default=12)
    parser.add_argument("--late-replies", type=int, default=100)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    print(json.dumps(measure(args.cycle_ms / 1000.0, args.late_replies)))


if __name__ == "__main__":
    main()
