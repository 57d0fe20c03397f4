"""The public RSI peers' exchange, ported, against this project's simulated controller and gateway.

Written from reading ROS-Industrial's ``kuka_experimental`` (``kuka_rsi_hw_interface``: ``rsi_state.h``,
``rsi_command.h``, ``kuka_hardware_interface.cpp``, ``krl/KR_C4``; ``kuka_rsi_simulator``) and kroshu's
``kuka_drivers`` (``kuka_rsi_driver``: ``rsi_state.hpp``, ``rsi_command.hpp``, ``krl/KSS``;
``kuka_rsi_simulator``), their message formats and field parsing as they do it:

- the drivers' state parser reads ``AIPos``, ``ASPos``, ``RIst``, ``RSol`` and ``IPOC`` unconditionally
  (the C++ dereferences each element it looks up; a missing attribute leaves 0.0);
- the drivers answer ``<Sen Type="ImFree|KROSHU"><AK A1..A6/>[<Stop>0</Stop>]<IPOC/></Sen>``, each value
  written by ``std::to_string`` (six decimals), ``AK`` = the commanded axes minus the ``ASPos`` of the first
  datagram, in degrees (``RSI_ON(#ABSOLUTE)``); ROS-Industrial's configuration has ``HOLDON="0"``, kroshu's
  ``HOLDON="1"``;
- the peers' controller simulators send ``<Rob TYPE="KUKA">`` with zero ``RIst`` (and ``RSol``),
  ``AIPos`` (and ``ASPos``, ROS-Industrial's), ``Delay`` and ``IPOC`` (ROS-Industrial's counts milliseconds,
  kroshu's cycles), read ``AK`` (and kroshu's ``Stop``) from the reply and set the axes to
  ``start + AK``.

Both ways at 4 and 12 ms: a ported driver against the simulated KR C4 (kroshu's over UDP in real time;
ROS-Industrial's, whose HOLDON="0" configuration stops RSI on any late reply, in lockstep through the
codec so a loaded machine cannot make it miss one), and a ported controller simulator against the gateway
over UDP (it waits for each reply as the peers' scripts do).
"""

from __future__ import annotations

import math
import socket
import threading
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from app.geometry.transforms import T_from_xyzabc, T_to_xyzabc
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from app.robots.arm.rsi import Correction, CorrectionMode, decode_correction, encode_correction, encode_robot_state
from sim.kuka import ControllerConfig, SimulatedKukaController
from sim.world import SimClock
from workers.gateway.kuka import CommandStatus, GatewayConfig, KukaRsiGateway

AXES = ("A1", "A2", "A3", "A4", "A5", "A6")
CARTESIAN = ("X", "Y", "Z", "A", "B", "C")
PEER_START_DEG = np.array([0.0, -90.0, 90.0, 0.0, 90.0, 0.0])  # the peers' ros_rsi.src start position
T_START = T_from_xyzabc([1.5, 0.0, 0.8], [0.0, 0.0, 0.0])


class PeerCrash(Exception):
    """What the C++ driver would do instead: dereference a missing element."""


# ---- the drivers' side (kuka_rsi_hw_interface, kuka_rsi_driver) ----------------------------------------
class DriverState:
    """Port of the drivers' ``RSIState``: every element read, none optional."""

    def __init__(self, xml: bytes) -> None:
        rob = ET.fromstring(xml)
        if rob.tag != "Rob":
            raise PeerCrash("no <Rob>")

        def element(tag: str) -> ET.Element:
            found = rob.find(tag)
            if found is None:
                raise PeerCrash(f"<{tag}> missing: the parser dereferences a null element")
            return found

        def values(tag: str, names: tuple[str, ...]) -> list[float]:
            el = element(tag)
            return [float(el.get(n)) if el.get(n) is not None else 0.0 for n in names]  # TiXml leaves 0.0

        self.positions = values("AIPos", AXES)
        self.initial_positions = values("ASPos", AXES)
        self.cart_position = values("RIst", CARTESIAN)
        self.initial_cart_position = values("RSol", CARTESIAN)
        self.ipoc = int(element("IPOC").text)


def driver_command(corrections_deg: list[float], ipoc: int, kroshu: bool) -> bytes:
    """Port of the drivers' ``RSICommand``: ``AK`` with ``std::to_string`` values (kroshu's adds ``Stop``)."""
    ak = " ".join(f'{a}="{v:f}"' for a, v in zip(AXES, corrections_deg, strict=True))
    sen_type, stop = ("KROSHU", "<Stop>0</Stop>") if kroshu else ("ImFree", "")
    return f'<Sen Type="{sen_type}"><AK {ak} />{stop}<IPOC>{ipoc}</IPOC></Sen>'.encode()


class PortedDriver:
    """Port of the hardware interface's start / read / write: the first datagram fixes the reference
    (``ASPos``) and the command (``AIPos``); each reply sends ``command - ASPos`` in degrees. The command
    here ramps A1 by +4 and A3 by -3 degrees over 0.5 s of the controller's IPOC time."""

    RAMP_DEG = np.array([4.0, 0.0, -3.0, 0.0, 0.0, 0.0])
    RAMP_MS = 500

    def __init__(self, kroshu: bool) -> None:
        self.kroshu = kroshu
        self.states: list[DriverState] = []
        self.initial: np.ndarray | None = None
        self.start_ipoc = 0

    def answer(self, xml: bytes) -> bytes:
        state = DriverState(xml)
        self.states.append(state)
        if self.initial is None:
            self.initial = np.array(state.initial_positions)
            self.command_start = np.array(state.positions)
            self.start_ipoc = state.ipoc
        share = min(1.0, (state.ipoc - self.start_ipoc) / self.RAMP_MS)
        command = self.command_start + share * self.RAMP_DEG
        return driver_command(list(command - self.initial), state.ipoc, self.kroshu)


def simulated_controller(cycle_s: float, holdon: bool, sensor_address, scale: float = 1.0) -> SimulatedKukaController:
    q0 = KR_ARM.ik(T_START @ np.linalg.inv(KR_GRIPPER.T_flange_tcp))
    config = ControllerConfig(cycle_s=cycle_s, correction_mode=CorrectionMode.joint, holdon=holdon)
    return SimulatedKukaController(KR_ARM, KR_GRIPPER.T_flange_tcp, q0, sensor_address, SimClock(scale), config)


def assert_kr_c4_values(driver: PortedDriver, cycle_s: float) -> None:
    """What the driver parsed is what a KR C4 reports: RIst the tool pose of AIPos, RSol the one of ASPos
    (millimetres and degrees), ASPos the session's start, IPOC milliseconds one cycle apart."""
    first, last = driver.states[0], driver.states[-1]
    for state in (first, last):
        for axes, pose in (
            (state.positions, state.cart_position),
            (state.initial_positions, state.initial_cart_position),
        ):
            T = KR_ARM.fk(np.radians(axes)) @ KR_GRIPPER.T_flange_tcp
            xyz_m, abc_deg = T_to_xyzabc(T)
            assert np.allclose(pose[:3], np.array(xyz_m) * 1000.0, atol=1e-3)
            assert np.allclose(pose[3:], abc_deg, atol=1e-4)
    assert last.initial_positions == first.initial_positions
    steps = np.diff([s.ipoc for s in driver.states])
    assert steps.min() >= round(cycle_s * 1000) and np.all(steps % round(cycle_s * 1000) == 0)


@pytest.mark.parametrize("cycle_s", [0.004, 0.012])
def test_kroshus_driver_drives_the_simulated_controller_over_udp(cycle_s):
    """kroshu's configuration (AK, HOLDON="1") in real time: the ramp arrives, RSI keeps running."""
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    server.settimeout(1.0)
    driver = PortedDriver(kroshu=True)
    controller = simulated_controller(cycle_s, holdon=True, sensor_address=server.getsockname())
    done = threading.Event()

    def serve() -> None:
        while not done.is_set():
            try:
                xml, robot = server.recvfrom(1024)
            except TimeoutError:
                continue
            server.sendto(driver.answer(xml), robot)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        start_deg = np.degrees(controller.q)
        controller.start()
        deadline = time.monotonic() + 10.0
        while (not driver.states or driver.states[-1].ipoc - driver.start_ipoc < 800) and time.monotonic() < deadline:
            time.sleep(0.02)
    finally:
        done.set()
        thread.join(2.0)
        controller.close()
        server.close()
    assert controller.fault is None
    assert np.allclose(np.degrees(controller.q), start_deg + PortedDriver.RAMP_DEG, atol=0.01)
    assert_kr_c4_values(driver, cycle_s)


@pytest.mark.parametrize("cycle_s", [0.004, 0.012])
def test_ros_industrial_driver_drives_the_simulated_controller(cycle_s):
    """ROS-Industrial's configuration (AK, HOLDON="0"), cycle by cycle through the datagrams."""
    controller = simulated_controller(cycle_s, holdon=False, sensor_address=("127.0.0.1", 9))
    driver = PortedDriver(kroshu=False)
    try:
        start_deg = np.degrees(controller.q)
        ms = round(cycle_s * 1000)
        for k in range(1, round(0.8 / cycle_s)):
            reply = driver.answer(encode_robot_state(controller.state(k * ms)))
            controller.receive(decode_correction(reply))
        assert controller.fault is None and controller.late_replies == 0
        assert np.allclose(np.degrees(controller.q), start_deg + PortedDriver.RAMP_DEG, atol=0.01)
        assert_kr_c4_values(driver, cycle_s)
    finally:
        controller.close()


# ---- the controller simulators' side (kuka_rsi_simulator) ----------------------------------------------
def ros_industrial_rob(act_deg: np.ndarray, setpoint_deg: np.ndarray, timeout_count: int, ipoc: int) -> bytes:
    """Port of ROS-Industrial's simulator's ``create_rsi_xml_rob``: zero Cartesian poses."""
    root = ET.Element("Rob", {"TYPE": "KUKA"})
    ET.SubElement(root, "RIst", dict.fromkeys(CARTESIAN, "0.0"))
    ET.SubElement(root, "RSol", dict.fromkeys(CARTESIAN, "0.0"))
    ET.SubElement(root, "AIPos", {a: str(v) for a, v in zip(AXES, act_deg, strict=True)})
    ET.SubElement(root, "ASPos", {a: str(v) for a, v in zip(AXES, setpoint_deg, strict=True)})
    ET.SubElement(root, "Delay", {"D": str(timeout_count)})
    ET.SubElement(root, "IPOC").text = str(ipoc)
    return ET.tostring(root)


def kroshu_rob(act_deg: np.ndarray, timeout_count: int, ipoc: int) -> bytes:
    """Port of kroshu's simulator's ``create_rsi_xml_rob``: no RSol, no ASPos."""
    root = ET.Element("Rob", {"TYPE": "KUKA"})
    ET.SubElement(root, "RIst", dict.fromkeys(CARTESIAN, "0.0"))
    ET.SubElement(root, "AIPos", {a: str(v) for a, v in zip(AXES, act_deg, strict=True)})
    ET.SubElement(root, "Delay", {"D": str(timeout_count)})
    ET.SubElement(root, "IPOC").text = str(ipoc)
    return ET.tostring(root, encoding="utf-8", method="xml").replace(b" />", b"/>")


def parse_sen(data: bytes, kroshu: bool) -> tuple[np.ndarray, int, bool]:
    """Port of the simulators' ``parse_rsi_xml_sen``: ``AK``'s attributes and the IPOC (kroshu's: ``Stop``
    too), each looked up without a check, as they do."""
    root = ET.fromstring(data)
    ak = root.find("AK").attrib
    correction = np.array([ak[a] for a in AXES]).astype(np.float64)
    stop = bool(int(root.find("Stop").text)) if kroshu else False
    return correction, int(root.find("IPOC").text), stop


def test_a_cartesian_reply_is_what_the_peers_simulators_fail_on():
    with pytest.raises(AttributeError):
        parse_sen(encode_correction(Correction(4, digital_outputs=0)), kroshu=False)


@pytest.mark.parametrize("kroshu", [False, True], ids=["ros-industrial", "kroshu"])
@pytest.mark.parametrize("cycle_s", [0.004, 0.012])
def test_the_peers_simulated_controller_is_driven_by_the_gateway(cycle_s, kroshu):
    gateway = KukaRsiGateway(GatewayConfig(cycle_s=cycle_s, correction_mode=CorrectionMode.joint)).start()
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.settimeout(1.0)
    start = PEER_START_DEG.copy()
    act = start.copy()
    T0 = KR_ARM.fk(np.radians(start)) @ KR_GRIPPER.T_flange_tcp
    target = T0 @ T_from_xyzabc([0.03, -0.02, 0.02], [3.0, 0.0, 0.0])
    ipoc, late = 0, 0
    try:
        command = gateway.move_to(target)
        for _ in range(round(3.0 / cycle_s)):
            rob = kroshu_rob(act, late, ipoc) if kroshu else ros_industrial_rob(act, start, late, ipoc)
            robot.sendto(rob, gateway.address)
            correction, ipoc_received, stop = parse_sen(robot.recv(1024), kroshu)
            assert ipoc_received == ipoc and not stop
            act = start + correction
            ipoc += 1 if kroshu else round(cycle_s * 1000)
            if gateway.status(command) == CommandStatus.done:
                break
        assert gateway.status(command) == CommandStatus.done
        T = KR_ARM.fk(np.radians(act)) @ KR_GRIPPER.T_flange_tcp
        assert np.linalg.norm(T[:3, 3] - target[:3, 3]) <= 0.0005
        angle = math.degrees(np.arccos(np.clip((np.trace(T[:3, :3].T @ target[:3, :3]) - 1) / 2, -1, 1)))
        assert angle <= 0.1
        assert gateway.bad_datagrams == 0
    finally:
        robot.close()
        gateway.close()
