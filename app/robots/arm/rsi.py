"""KUKA Robot Sensor Interface (RSI) messages: the XML a controller and a sensor exchange each cycle.

Every interpolation cycle (4 ms or 12 ms) a KUKA controller running RSI sends its state as a ``<Rob>``
datagram and expects, within the same cycle, a ``<Sen>`` reply that echoes its ``IPOC`` (the cycle's
time stamp) and carries Cartesian corrections ``RKorr``::

    <Rob Type="KUKA"><RIst X="..." Y="..." Z="..." A="..." B="..." C="..."/>
      <AIPos A1="..." ... A6="..."/><Digout o1="0" o2="0"/><Delay D="0"/><IPOC>4711</IPOC></Rob>
    <Sen Type="ImFree"><RKorr X="..." Y="..." Z="..." A="..." B="..." C="..."/><DiO>1</DiO>
      <IPOC>4711</IPOC></Sen>

On the wire lengths are millimetres and angles degrees (KUKA A, B, C: intrinsic Z-Y'-X''); this module
turns them into SI (metres, radians, 4x4 poses) at the edge, so the simulated controller and the gateway
never see millimetres. ``RKorr`` is a relative correction in the robot base frame: the commanded tool
pose moves by ``T_new = T_correction (rotation about the tool point) then translation``; see
:func:`apply_correction`. ``Delay D`` is the controller's count of late replies.

Parsing uses the standard library's expat-based ElementTree; a datagram longer than
:data:`MAX_DATAGRAM_BYTES` or without the fields above is an :class:`InputError`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from app.core.problems import InputError
from app.geometry.transforms import T_from_xyzabc, T_to_xyzabc, euler_zyx_deg_to_R

MAX_DATAGRAM_BYTES = 8192
"""Longer datagrams are refused before parsing (a real RSI message is a few hundred bytes)."""

AXES = ("A1", "A2", "A3", "A4", "A5", "A6")
CARTESIAN = ("X", "Y", "Z", "A", "B", "C")


@dataclass(frozen=True)
class RobotState:
    """What the controller reports in one cycle (``<Rob>``).

    ``T_base_tcp``: actual tool pose in the robot base frame (metres); ``axes_rad``: A1..A6 in radians;
    ``digital_outputs``: output number -> on; ``late_replies``: the controller's count of late replies.
    """

    ipoc: int
    T_base_tcp: np.ndarray
    axes_rad: tuple[float, ...]
    digital_outputs: dict[int, bool]
    late_replies: int = 0


@dataclass(frozen=True)
class Correction:
    """The sensor's reply for one cycle (``<Sen>``).

    ``translation_m``: shift of the tool point in the base frame (metres); ``rotation_deg``: KUKA angles
    (A about z, B about y', C about x'') of the rotation applied about the tool point, in degrees;
    ``digital_outputs``: the outputs' wanted state as a bit field (bit 0 = output 1).
    """

    ipoc: int
    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    digital_outputs: int = 0


def _fmt(value: float) -> str:
    return f"{value:.4f}"


def encode_robot_state(state: RobotState) -> bytes:
    """The ``<Rob>`` datagram for ``state``."""
    rob = ET.Element("Rob", Type="KUKA")
    xyz_m, abc_deg = T_to_xyzabc(state.T_base_tcp)
    values = [v * 1000.0 for v in xyz_m] + list(abc_deg)
    ET.SubElement(rob, "RIst", {k: _fmt(v) for k, v in zip(CARTESIAN, values, strict=True)})
    ET.SubElement(rob, "AIPos", {k: _fmt(math.degrees(v)) for k, v in zip(AXES, state.axes_rad, strict=True)})
    ET.SubElement(rob, "Digout", {f"o{n}": str(int(on)) for n, on in sorted(state.digital_outputs.items())})
    ET.SubElement(rob, "Delay", D=str(state.late_replies))
    ET.SubElement(rob, "IPOC").text = str(state.ipoc)
    return ET.tostring(rob)


def encode_correction(correction: Correction) -> bytes:
    """The ``<Sen>`` datagram for ``correction``."""
    sen = ET.Element("Sen", Type="ImFree")
    values = [v * 1000.0 for v in correction.translation_m] + list(correction.rotation_deg)
    ET.SubElement(sen, "RKorr", {k: _fmt(v) for k, v in zip(CARTESIAN, values, strict=True)})
    ET.SubElement(sen, "DiO").text = str(correction.digital_outputs)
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


def _cartesian(root: ET.Element, tag: str, title: str) -> tuple[list[float], list[float]]:
    """Position in metres and KUKA angles in degrees of a ``X Y Z A B C`` element."""
    values = [_number(root, tag, k, title) for k in CARTESIAN]
    return [v / 1000.0 for v in values[:3]], values[3:]


def decode_robot_state(datagram: bytes) -> RobotState:
    """The :class:`RobotState` of a ``<Rob>`` datagram; :class:`InputError` when it is not one."""
    title = "Invalid RSI Rob message"
    root = _parse(datagram, "Rob")
    xyz_m, abc_deg = _cartesian(root, "RIst", title)
    axes_rad = tuple(math.radians(_number(root, "AIPos", a, title)) for a in AXES)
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
        T_base_tcp=T_from_xyzabc(xyz_m, abc_deg),
        axes_rad=axes_rad,
        digital_outputs=outputs,
        late_replies=late,
    )


def decode_correction(datagram: bytes) -> Correction:
    """The :class:`Correction` of a ``<Sen>`` datagram; :class:`InputError` when it is not one."""
    title = "Invalid RSI Sen message"
    root = _parse(datagram, "Sen")
    xyz_m, abc_deg = _cartesian(root, "RKorr", title)
    outputs = int(_number(root, "DiO", None, title, int)) if root.find("DiO") is not None else 0
    if outputs < 0:
        raise InputError.at(title, "negative bit field", "DiO")
    return Correction(
        ipoc=int(_number(root, "IPOC", None, title, int)),
        translation_m=(xyz_m[0], xyz_m[1], xyz_m[2]),
        rotation_deg=(abc_deg[0], abc_deg[1], abc_deg[2]),
        digital_outputs=outputs,
    )


def apply_correction(T_base_tcp: np.ndarray, correction: Correction) -> np.ndarray:
    """The tool pose after a relative base-frame correction: rotate about the tool point, then shift."""
    out = np.array(T_base_tcp, dtype=float)
    out[:3, :3] = euler_zyx_deg_to_R(*correction.rotation_deg) @ out[:3, :3]
    out[:3, 3] += np.asarray(correction.translation_m, dtype=float)
    return out


def output_on(bits: int, output: int) -> bool:
    """Whether digital output number ``output`` (1-based) is on in an RSI ``DiO`` bit field."""
    return bool((bits >> (output - 1)) & 1)
