"""The simulated KR C4's RSI session on a simulated wall clock: fixed cycles whatever the sensor does, the
timeout after exactly N missed replies, RSI stopped until restarted, the per-cycle correction limit, HOLDON,
the sensor's Stop, and the gateway's axis corrections (AK) driving it.

The clock and network are test doubles with the interfaces ``sim.kuka`` uses (``CycleClock``, ``RsiLink``):
wall time moves only when the controller sleeps or waits for a reply, or when the test says the host spent
time, so the timing is asserted exactly and a loaded machine changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from app.geometry.transforms import T_from_xyzabc
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from app.robots.arm.rsi import (
    Correction,
    CorrectionMode,
    decode_correction,
    decode_robot_state,
    encode_correction,
    encode_robot_state,
)
from sim.kuka import ControllerConfig, SimulatedKukaController, obey_operator
from workers.gateway.kuka import CommandStatus, GatewayConfig, KukaRsiGateway

T_START = T_from_xyzabc([1.5, 0.0, 0.8], [0.0, 0.0, 0.0])  # gripper straight down, 1.5 m out
Q_START = KR_ARM.ik(T_START @ np.linalg.inv(KR_GRIPPER.T_flange_tcp))


class SimulatedWallClock:
    """``sim.world.SimClock``'s pacing on a wall clock that only moves when someone waits or works."""

    def __init__(self, scale: float = 1.0) -> None:
        self.scale = scale
        self.wall_s = 0.0
        self.origin_s = 0.0
        self.t_s = 0.0

    def now_s(self) -> float:
        return self.t_s

    def wall_now_s(self) -> float:
        return self.wall_s

    def wall_time_s(self, t_s: float) -> float:
        return self.origin_s + t_s / self.scale

    def advance_to(self, t_s: float, max_lag_s: float) -> None:
        lag_s = self.wall_time_s(t_s) - self.wall_s
        if lag_s > 0:
            self.wall_s += lag_s
        elif lag_s < -max_lag_s:
            self.origin_s -= lag_s
        self.t_s = max(self.t_s, t_s)


class ScriptedSensor:
    """The network and a sensor: ``reply_after_s(ipoc)`` gives the wall delay of the reply to ``<Rob>``
    ``ipoc`` (None: no reply), ``reply(state)`` the reply; ``host_s`` is the wall time the controller's
    host spends on each cycle after its reply."""

    def __init__(
        self,
        clock: SimulatedWallClock,
        reply_after_s: Callable[[int], float | None],
        reply: Callable[..., Correction] | None = None,
        host_s: float = 0.0,
    ) -> None:
        self.clock = clock
        self.reply_after_s = reply_after_s
        self.reply = reply or (lambda state: Correction(state.ipoc))
        self.host_s = host_s
        self.sent: list[tuple[float, int, int]] = []  # wall time, IPOC, Delay of each <Rob>
        self._pending: tuple[float, bytes] | None = None

    def send(self, datagram: bytes) -> None:
        state = decode_robot_state(datagram)
        self.sent.append((self.clock.wall_s, state.ipoc, state.late_replies))
        delay = self.reply_after_s(state.ipoc)
        self._pending = None if delay is None else (self.clock.wall_s + delay, encode_correction(self.reply(state)))

    def receive(self, timeout_s: float) -> bytes | None:
        if self._pending is not None and self._pending[0] <= self.clock.wall_s + timeout_s:
            arrival, datagram = self._pending
            self._pending = None
            self.clock.wall_s = max(self.clock.wall_s, arrival) + self.host_s
            return datagram
        self.clock.wall_s += timeout_s
        return None

    def close(self) -> None:
        pass


def controller_with(sensor: ScriptedSensor, **config) -> SimulatedKukaController:
    return SimulatedKukaController(
        KR_ARM,
        KR_GRIPPER.T_flange_tcp,
        Q_START,
        ("127.0.0.1", 9),
        sensor.clock,
        ControllerConfig(**config),
        link=sensor,
    )


@pytest.mark.parametrize("cycle_s", [0.004, 0.012])
def test_cycles_start_on_a_fixed_clock_whatever_the_sensor_does(cycle_s):
    """Every other reply comes too late (1.5 cycles): it is counted late, and the next cycle still starts on
    the clock; no cycle is stretched and none is bunched after."""
    clock = SimulatedWallClock()
    sensor = ScriptedSensor(clock, lambda ipoc: 0.3 * cycle_s if (ipoc // round(cycle_s * 1000)) % 2 else 1.5 * cycle_s)
    controller = controller_with(sensor, cycle_s=cycle_s)
    controller.run(max_cycles=30)
    ticks = np.array([wall for wall, _, _ in sensor.sent])
    assert len(ticks) == 30
    assert np.allclose(ticks, cycle_s * np.arange(1, 31), atol=1e-12)
    assert [ipoc for _, ipoc, _ in sensor.sent] == [round(k * cycle_s * 1000) for k in range(1, 31)]
    assert controller.late_replies == 15 and controller.fault is None
    assert [delay for _, _, delay in sensor.sent][-1] == 14  # Delay: the late replies of the session so far


def test_the_host_spending_longer_than_a_cycle_slows_simulated_time_and_bunches_nothing():
    """A host spending 20 ms of each 12 ms cycle: simulated time runs slower, each reply is on time, and the
    controller never sends two cycles closer than one cycle apart to catch up."""
    clock = SimulatedWallClock()
    sensor = ScriptedSensor(clock, lambda ipoc: 0.001, host_s=0.020)
    controller = controller_with(sensor, cycle_s=0.012)
    controller.run(max_cycles=20)
    gaps = np.diff([wall for wall, _, _ in sensor.sent])
    assert controller.late_replies == 0
    assert gaps.min() >= 0.012 and gaps.max() == pytest.approx(0.021)
    assert clock.now_s() == pytest.approx(20 * 0.012)  # 40 cycles of simulated time, whatever the wall took


def test_faster_than_real_time_the_sensor_still_gets_a_real_cycle_to_reply():
    clock = SimulatedWallClock(scale=8.0)  # 1.5 ms of wall time per 12 ms cycle at full pace
    sensor = ScriptedSensor(clock, lambda ipoc: 0.005)
    controller = controller_with(sensor, cycle_s=0.012)
    controller.run(max_cycles=20)
    assert controller.late_replies == 0
    assert [ipoc for _, ipoc, _ in sensor.sent] == [12 * k for k in range(1, 21)]


@pytest.mark.parametrize("cycle_s", [0.004, 0.012])
def test_timeout_after_exactly_n_missed_replies_then_stopped_until_restarted(cycle_s):
    clock = SimulatedWallClock()
    ms = round(cycle_s * 1000)
    sensor = ScriptedSensor(clock, lambda ipoc: 0.0005 if ipoc <= 10 * ms else None, host_s=0.0003)
    controller = controller_with(sensor, cycle_s=cycle_s, max_late_replies=100)
    controller.run(max_cycles=120)
    assert controller.fault == "RSI stopped: 100 late replies in a row"
    assert len(sensor.sent) == 110  # 10 answered, 100 missed, then nothing sent while stopped
    first_missed, last_missed = sensor.sent[10][0], sensor.sent[109][0]
    assert last_missed - first_missed == pytest.approx(99 * cycle_s, abs=1e-9)  # 100 cycles: no stretching
    assert clock.now_s() == pytest.approx(120 * cycle_s)  # the controller's clock went on, RSI stopped

    assert obey_operator(controller, "restart\n") == "RSI restarted after: RSI stopped: 100 late replies in a row"
    assert controller.fault is None and controller.late_replies == 0
    sensor.reply_after_s = lambda ipoc: 0.0005
    controller.run(max_cycles=5)
    assert [delay for _, _, delay in sensor.sent[110:]] == [0] * 5  # the count restarts with the session
    assert controller.late_replies == 0


def step(controller: SimulatedKukaController, reply: Callable[..., Correction | None], cycles: int = 1) -> None:
    """``cycles`` RSI cycles through the codec, without a network; ``reply(state)`` None: a missed reply."""
    for _ in range(cycles):
        state = decode_robot_state(encode_robot_state(controller.state(controller.cycles + 1)))
        correction = reply(state)
        controller.receive(None if correction is None else decode_correction(encode_correction(correction)))


def offline_controller(**config) -> SimulatedKukaController:
    clock = SimulatedWallClock()
    return controller_with(ScriptedSensor(clock, lambda ipoc: None), **config)


def test_a_cartesian_correction_over_the_per_cycle_limit_stops_rsi():
    controller = offline_controller(cycle_s=0.012)
    step(controller, lambda s: Correction(s.ipoc, (0.020, 0.0, 0.0)), 1)  # 20 mm: within the 24 mm limit
    assert controller.fault is None
    step(controller, lambda s: Correction(s.ipoc, (0.0, 0.0, -0.100)), 1)  # 100 mm in one 12 ms cycle
    assert controller.fault == "RSI stopped: correction of 100.0 mm in one cycle (limit 24.0 mm)"
    before = controller.T_base_tcp()
    step(controller, lambda s: Correction(s.ipoc, (0.001, 0.0, 0.0)), 20)
    assert np.array_equal(controller.T_base_tcp(), before)  # stopped: later replies move nothing
    assert np.linalg.norm(controller.T_command[:3, 3] - before[:3, 3]) == 0.0  # the 100 mm was not taken


def test_a_rotation_or_axis_correction_over_the_limit_stops_rsi():
    controller = offline_controller()
    step(controller, lambda s: Correction(s.ipoc, rotation_deg=(0.0, 4.0, 0.0)))
    assert controller.fault == "RSI stopped: correction of 4.000 deg in one cycle (limit 3.0 deg)"
    joint = offline_controller(correction_mode=CorrectionMode.joint)
    ak = [0.0] * 6
    for a2_deg in (1.0, 2.5, 7.0):  # steps of 1.0, 1.5, then 4.5 deg
        ak[1] = math.radians(a2_deg)
        step(joint, lambda s, ak=tuple(ak): Correction(s.ipoc, axis_correction_rad=ak))
    assert joint.fault == "RSI stopped: A2 correction changed by 4.500 deg in one cycle (limit 3.0 deg)"


def test_holdon_repeats_the_last_correction_where_zero_holds():
    def after(holdon: bool) -> float:
        controller = offline_controller(holdon=holdon)
        step(controller, lambda s: Correction(s.ipoc, (0.001, 0.0, 0.0)), 3)
        step(controller, lambda s: None, 2)  # two missed replies
        return float(controller.T_command[0, 3] - T_START[0, 3])

    assert after(holdon=False) == pytest.approx(0.003, abs=1e-9)
    assert after(holdon=True) == pytest.approx(0.005, abs=1e-9)


def test_without_holdon_a_missed_axis_correction_falls_back_to_the_setpoint_and_stops_rsi():
    """In absolute AK mode a missed reply without HOLDON means zero correction, back to ASPos: once the arm
    has been corrected by more than the step limit, that is refused (ROS-Industrial's HOLDON="0")."""
    controller = offline_controller(correction_mode=CorrectionMode.joint)
    for k in range(1, 6):
        step(controller, lambda s, k=k: Correction(s.ipoc, axis_correction_rad=(math.radians(k), 0, 0, 0, 0, 0)))
    step(controller, lambda s: None)
    assert controller.fault == "RSI stopped: A1 correction changed by 5.000 deg in one cycle (limit 3.0 deg)"
    held = offline_controller(correction_mode=CorrectionMode.joint, holdon=True)
    step(held, lambda s: Correction(s.ipoc, axis_correction_rad=(math.radians(1.0), 0, 0, 0, 0, 0)))
    step(held, lambda s: None, 3)
    assert held.fault is None and held.late_replies == 3


def test_a_reply_in_the_other_mode_counts_as_missed_and_stop_ends_rsi():
    controller = offline_controller(correction_mode=CorrectionMode.joint, max_late_replies=3)
    step(controller, lambda s: Correction(s.ipoc, (0.001, 0.0, 0.0)), 3)  # RKorr to an AK configuration
    assert controller.fault == "RSI stopped: 3 late replies in a row"
    stopped = offline_controller()
    step(stopped, lambda s: Correction(s.ipoc, stop=True))
    assert stopped.fault == "RSI stopped by the sensor"


def test_the_gateway_drives_the_controller_with_axis_corrections():
    controller = offline_controller(correction_mode=CorrectionMode.joint)
    gateway = KukaRsiGateway(GatewayConfig(correction_mode=CorrectionMode.joint))
    try:
        target = T_START @ T_from_xyzabc([0.04, -0.03, 0.03], [5.0, 0.0, 0.0])
        command = gateway.move_to(target)
        for _ in range(250):
            step(controller, gateway.handle)
            if gateway.status(command) == CommandStatus.done:
                break
        assert gateway.status(command) == CommandStatus.done and controller.fault is None
        assert np.linalg.norm(controller.T_base_tcp()[:3, 3] - target[:3, 3]) <= 0.0005
        held = controller.q.copy()
        step(controller, gateway.handle, 20)  # holding: the last AK again, the arm stays
        assert np.degrees(np.abs(controller.q - held)).max() < 1e-3
        controller.rsi_on()  # a new session: ASPos where the arm stands, so the same axes are another AK
        step(controller, gateway.handle, 20)
        assert controller.fault is None and np.degrees(np.abs(controller.q - held)).max() < 1e-3
    finally:
        gateway.close()
