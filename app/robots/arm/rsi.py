"""KUKA Robot Sensor Interface (RSI) messages: the XML a controller and a sensor exchange each cycle.

Every interpolation cycle (4 ms or 12 ms) a KUKA controller running RSI sends its state as a ``<Rob>``
datagram and expects, within the same cycle, a ``<Sen>`` reply that echoes its ``IPOC`` (the cycle's
time stamp, milliseconds) and carries the correction its RSI configuration reads::

    <Rob Type="KUKA"><RIst X=".." Y=".." Z=".." A=".." B=".." C=".."/><RSol X=".." ... C=".."/>
      <AIPos A1=".." ... A6=".."/><ASPos A1=".." ... A6=".."/><Digout o1="0"/><Delay D="0"/>
      <IPOC>4711</IPOC></Rob>
    <Sen Type="ImFree"><RKorr X=".." ... C=".."/><DiO>1</DiO><Stop>0</Stop><IPOC>4711</IPOC></Sen>
    <Sen Type="ImFree"><AK A1=".." ... A6=".."/><Stop>0</Stop><IPOC>4711</IPOC></Sen>

The ``<Rob>`` elements are those of the ``DEF_RIst DEF_RSol DEF_AIPos DEF_ASPos DEF_Delay`` send list of
the public KR C4 configurations (ROS-Industrial ``kuka_rsi_hw_interface``, kroshu ``kuka_rsi_driver``),
whose state parsers read all five unconditionally: ``RIst``/``AIPos`` the actual tool pose and axes,
``RSol``/``ASPos`` the path's setpoint (with ``RSI_MOVECORR`` the point where RSI was switched on; the
sensor's correction comes on top), ``Delay D`` the late replies of the session; ``Digout`` is this
project's gripper output.

A reply corrects in one of two modes (:class:`CorrectionMode`), as the RSI configuration chooses:
``RKorr`` (this project's gateway) shifts the commanded tool pose by a relative base-frame step each
cycle (see :func:`apply_correction`); ``AK`` (both public peers' configurations, ``RSI_ON(#ABSOLUTE)``)
gives each axis's correction from ``ASPos``, so the commanded axes are ``ASPos + AK``. ``DiO`` sets the
digital outputs (bit 0 = output 1); ``Stop`` 1 asks the controller to end RSI (kroshu's configuration).

On the wire lengths are millimetres and angles degrees (KUKA A, B, C: intrinsic Z-Y'-X''); this module
turns them into SI (metres, radians, 4x4 poses) at the edge. Parsing uses the standard library's
expat-based ElementTree; a datagram longer than :data:`MAX_DATAGRAM_BYTES` or without the fields above is
an :class:`InputError`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from app.core.problems import InputError
from app.geometry.transforms import T_from_xyzabc, T_to_xyzabc, euler_zyx_deg_to_R

MAX_DATAGRAM_BYTES = 8192
"""Longer datagrams are refused before parsing (a real RSI message is a few hundred bytes)."""

AXES = ("A1", "A2", "A3", "A4", "A5", "A6")
CARTESIAN = ("X", "Y", "Z", "A", "B", "C")


class CorrectionMode(StrEnum):
    """Which correction an RSI configuration reads from the sensor's reply."""

    cartesian = "RKorr"  # relative tool-pose step in the base frame, every cycle
    joint = "AK"  # absolute axis corrections from the path's setpoint ASPos


@dataclass(frozen=True)
class RobotState:
    """What the controller reports in one cycle (``<Rob>``).

    ``T_base_tcp``: actual tool pose in the robot base frame (metres, ``RIst``); ``axes_rad``: actual A1..A6
    in radians (``AIPos``); ``T_base_setpoint``/``setpoint_axes_rad``: the path's setpoint (``RSol``,
    ``ASPos``), None when a datagram lacks them; ``digital_outputs``: output number -> on;
    ``late_replies``: the controller's count of late replies this session (``Delay``).
    """

    ipoc: int
    T_base_tcp: np.ndarray
    axes_rad: tuple[float, ...]
    digital_outputs: dict[int, bool]
    late_replies: int = 0
    T_base_setpoint: np.ndarray | None = None
    setpoint_axes_rad: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Correction:
    """The sensor's reply for one cycle (``<Sen>``).

    Cartesian (``RKorr``): ``translation_m``, shift of the tool point in the base frame (metres), and
    ``rotation_deg``, KUKA angles (A about z, B about y', C about x'') of the rotation applied about the tool
    point, in degrees. Joint (``AK``): ``axis_correction_rad``, A1..A6's correction from ``ASPos`` in
    radians; when it is set the reply is a joint one and the Cartesian fields are unused.
    ``digital_outputs``: the outputs' wanted state as a bit field (bit 0 = output 1), None when the reply
    does not set them; ``stop``: the sensor asks to end RSI.
    """

    ipoc: int
    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    digital_outputs: int | None = 0
    axis_correction_rad: tuple[float, ...] | None = None
    stop: bool = False

    @property
    def mode(self) -> CorrectionMode:
        """The correction this reply carries."""
        return CorrectionMode.cartesian if self.axis_correction_rad is None else CorrectionMode.joint


def _fmt(value: float) -> str:
    return f"{value:.6f}"


def _pose_attributes(T: np.ndarray) -> dict[str, str]:
    xyz_m, abc_deg = T_to_xyzabc(T)
    values = [v * 1000.0 for v in xyz_m] + list(abc_deg)
    return {k: _fmt(v) for k, v in zip(CARTESIAN, values, strict=True)}


def _axes_attributes(axes_rad: tuple[float, ...]) -> dict[str, str]:
    return {k: _fmt(math.degrees(v)) for k, v in zip(AXES, axes_rad, strict=True)}


def encode_robot_state(state: RobotState) -> bytes:
    """The ``<Rob>`` datagram for ``state`` (``RSol``/``ASPos`` when the state has them)."""
    rob = ET.Element("Rob", Type="KUKA")
    ET.SubElement(rob, "RIst", _pose_attributes(state.T_base_tcp))
    if state.T_base_setpoint is not None:
        ET.SubElement(rob, "RSol", _pose_attributes(state.T_base_setpoint))
    ET.SubElement(rob, "AIPos", _axes_attributes(state.axes_rad))
    if state.setpoint_axes_rad is not None:
        ET.SubElement(rob, "ASPos", _axes_attributes(state.setpoint_axes_rad))
    ET.SubElement(rob, "Digout", {f"o{n}": str(int(on)) for n, on in sorted(state.digital_outputs.items())})
    ET.SubElement(rob, "Delay", D=str(state.late_replies))
    ET.SubElement(rob, "IPOC").text = str(state.ipoc)
    return ET.tostring(rob)


def encode_correction(correction: Correction) -> bytes:
    """The ``<Sen>`` datagram for ``correction``: ``RKorr`` or ``AK`` as its mode says."""
    sen = ET.Element("Sen", Type="ImFree")
    if correction.axis_correction_rad is None:
        values = [v * 1000.0 for v in correction.translation_m] + list(correction.rotation_deg)
        ET.SubElement(sen, "RKorr", {k: _fmt(v) for k, v in zip(CARTESIAN, values, strict=True)})
    else:
        ET.SubElement(sen, "AK", _axes_attributes(correction.axis_correction_rad))
    if correction.digital_outputs is not None:
        ET.SubElement(sen, "DiO").text = str(correction.digital_outputs)
    ET.SubElement(sen, "Stop").text = str(int(correction.stop))
    ET.SubElement(sen, "IPOC").text = str(correction.ipoc)
    return ET.tostring(sen)


def _parse(datagram: bytes, root_tag: str) -> ET.Element:
    title = f"Invalid RSI {root_tag} message"
    if len(datagram) > MAX_DATAGRAM_BYTES:
        raise InputError.at(title, f"longer than {MAX_DATAGRAM_BYTES} bytes")
    try:
        root = ET.fromstring(datagram)
    except ET.ParseError as exc:
        line, column = exc.position
        raise InputError.at(title, f"not XML: line {line}, column {column}") from exc
    if root.tag != root_tag:
        raise InputError.at(title, f"root element is <{root.tag}>, expected <{root_tag}>")
    return root


def _number(root: ET.Element, tag: str, attr: str | None, title: str, kind: type = float) -> float:
    element = root.find(tag)
    if element is None:
        raise InputError.at(title, "missing", tag)
    text = element.text if attr is None else element.get(attr)
    loc = (tag,) if attr is None else (tag, attr)
    if text is None:
        raise InputError.at(title, "missing", *loc)
    try:
        value = kind(text.strip())
    except ValueError as exc:
        raise InputError.at(title, f"not a number: {text!r}", *loc) from exc
    if not math.isfinite(value):
        raise InputError.at(title, f"not finite: {text!r}", *loc)
    return value


def _pose(root: ET.Element, tag: str, title: str) -> np.ndarray:
    """The pose of an ``X Y Z A B C`` element (millimetres and KUKA degrees on the wire)."""
    values = [_number(root, tag, k, title) for k in CARTESIAN]
    return T_from_xyzabc([v / 1000.0 for v in values[:3]], values[3:])


def _axes(root: ET.Element, tag: str, title: str) -> tuple[float, ...]:
    """A1..A6 of an axis element, in radians (degrees on the wire)."""
    return tuple(math.radians(_number(root, tag, a, title)) for a in AXES)


def decode_robot_state(datagram: bytes) -> RobotState:
    """The :class:`RobotState` of a ``<Rob>`` datagram; :class:`InputError` when it is not one."""
    title = "Invalid RSI Rob message"
    root = _parse(datagram, "Rob")
    outputs: dict[int, bool] = {}
    digout = root.find("Digout")
    if digout is not None:
        for name, text in digout.attrib.items():
            if not (name.startswith("o") and name[1:].isdigit()) or text not in ("0", "1"):
                raise InputError.at(title, f'expected oN="0|1", got {name}={text!r}', "Digout", name)
            outputs[int(name[1:])] = text == "1"
    late = int(_number(root, "Delay", "D", title, int)) if root.find("Delay") is not None else 0
    return RobotState(
        ipoc=int(_number(root, "IPOC", None, title, int)),
        T_base_tcp=_pose(root, "RIst", title),
        axes_rad=_axes(root, "AIPos", title),
        digital_outputs=outputs,
        late_replies=late,
        T_base_setpoint=_pose(root, "RSol", title) if root.find("RSol") is not None else None,
        setpoint_axes_rad=_axes(root, "ASPos", title) if root.find("ASPos") is not None else None,
    )


def decode_correction(datagram: bytes) -> Correction:
    """The :class:`Correction` of a ``<Sen>`` datagram (``RKorr`` or ``AK``, not both); :class:`InputError`
    when it is not one."""
    title = "Invalid RSI Sen message"
    root = _parse(datagram, "Sen")
    has_rkorr, has_ak = root.find("RKorr") is not None, root.find("AK") is not None
    if has_rkorr == has_ak:
        raise InputError.at(title, "expected one correction, RKorr or AK", "RKorr" if has_rkorr else "AK")
    outputs = int(_number(root, "DiO", None, title, int)) if root.find("DiO") is not None else None
    if outputs is not None and outputs < 0:
        raise InputError.at(title, "negative bit field", "DiO")
    stop = int(_number(root, "Stop", None, title, int)) if root.find("Stop") is not None else 0
    if stop not in (0, 1):
        raise InputError.at(title, f"expected 0 or 1, got {stop}", "Stop")
    ipoc = int(_number(root, "IPOC", None, title, int))
    if has_ak:
        return Correction(ipoc, digital_outputs=outputs, axis_correction_rad=_axes(root, "AK", title), stop=stop == 1)
    xyz_mm_abc = [_number(root, "RKorr", k, title) for k in CARTESIAN]
    return Correction(
        ipoc=ipoc,
        translation_m=(xyz_mm_abc[0] / 1000.0, xyz_mm_abc[1] / 1000.0, xyz_mm_abc[2] / 1000.0),
        rotation_deg=(xyz_mm_abc[3], xyz_mm_abc[4], xyz_mm_abc[5]),
        digital_outputs=outputs,
        stop=stop == 1,
    )


def apply_correction(T_base_tcp: np.ndarray, correction: Correction) -> np.ndarray:
    """The tool pose after a relative base-frame correction: rotate about the tool point, then shift."""
    out = np.array(T_base_tcp, dtype=float)
    out[:3, :3] = euler_zyx_deg_to_R(*correction.rotation_deg) @ out[:3, :3]
    out[:3, 3] += np.asarray(correction.translation_m, dtype=float)
    return out


RSI_RESTART = "rsi_restart"


def controller_topic(prefix: str, robot_id: int) -> str:
    """The broker topic on which an operator's act reaches robot ``robot_id``'s controller: ``{"action":
    "rsi_restart", "token_id"}`` starts RSI again after it stopped. A simulated KR C4 obeys it (``sim.kuka``);
    a real one is restarted at its teach pendant."""
    return f"{prefix}controller.{robot_id}.operator"


def rsi_restart_message(token_id: int) -> dict[str, int | str]:
    """The operator's RSI restart, by the token ``token_id``."""
    return {"action": RSI_RESTART, "token_id": int(token_id)}


def output_on(bits: int, output: int) -> bool:
    """Whether digital output number ``output`` (1-based) is on in an RSI ``DiO`` bit field."""
    return bool((bits >> (output - 1)) & 1)
