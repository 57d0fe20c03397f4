"""RSI codec: round trips in SI, the wire's millimetres and degrees, and refusal of bad datagrams."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from app.core.problems import InputError
from app.geometry.transforms import T_from_xyzabc, T_to_xyzabc, rotation_angle_rad
from app.robots.arm.rsi import (
    Correction,
    CorrectionMode,
    RobotState,
    apply_correction,
    decode_correction,
    decode_robot_state,
    encode_correction,
    encode_robot_state,
    output_on,
)


def test_robot_state_round_trip_and_wire_units():
    T = T_from_xyzabc([1.2345, -0.5, 0.75], [30.0, -10.0, 175.0])
    T_set = T_from_xyzabc([1.2, -0.5, 0.8], [30.0, -10.0, 175.0])
    state = RobotState(
        ipoc=123456,
        T_base_tcp=T,
        axes_rad=(0.1, -1.2, 1.5, 0.0, 0.3, -2.0),
        digital_outputs={1: True, 2: False},
        late_replies=3,
        T_base_setpoint=T_set,
        setpoint_axes_rad=(0.0, -1.5, 1.5, 0.0, 0.5, 0.0),
    )
    datagram = encode_robot_state(state)
    root = ET.fromstring(datagram)
    assert root.tag == "Rob" and root.get("Type") == "KUKA"
    # The elements of the KR C4 send list (DEF_RIst DEF_RSol DEF_AIPos DEF_ASPos DEF_Delay), in its order.
    assert [e.tag for e in root] == ["RIst", "RSol", "AIPos", "ASPos", "Digout", "Delay", "IPOC"]
    assert float(root.find("RIst").get("X")) == pytest.approx(1234.5)
    assert float(root.find("RIst").get("A")) == pytest.approx(30.0)
    assert float(root.find("RSol").get("Z")) == pytest.approx(800.0)
    assert float(root.find("AIPos").get("A2")) == pytest.approx(math.degrees(-1.2), abs=1e-6)
    assert float(root.find("ASPos").get("A5")) == pytest.approx(math.degrees(0.5), abs=1e-6)
    assert root.find("Digout").get("o1") == "1"
    back = decode_robot_state(datagram)
    assert back.ipoc == 123456
    assert back.late_replies == 3
    assert back.digital_outputs == {1: True, 2: False}
    assert np.allclose(back.T_base_tcp[:3, 3], T[:3, 3], atol=1e-7)
    assert rotation_angle_rad(back.T_base_tcp[:3, :3], T[:3, :3]) < math.radians(1e-5)
    assert np.allclose(back.axes_rad, state.axes_rad, atol=1e-7)
    assert np.allclose(back.T_base_setpoint, T_set, atol=1e-7)
    assert np.allclose(back.setpoint_axes_rad, state.setpoint_axes_rad, atol=1e-7)


def test_axis_correction_round_trip_in_degrees():
    c = Correction(ipoc=8, axis_correction_rad=(math.radians(1.5), 0.0, -0.01, 0.0, 0.0, 0.2), digital_outputs=None)
    datagram = encode_correction(c)
    root = ET.fromstring(datagram)
    assert root.find("RKorr") is None and root.find("DiO") is None and root.find("Stop").text == "0"
    assert float(root.find("AK").get("A1")) == pytest.approx(1.5)
    back = decode_correction(datagram)
    assert back.mode == CorrectionMode.joint and back.digital_outputs is None and not back.stop
    assert np.allclose(back.axis_correction_rad, c.axis_correction_rad, atol=1e-8)


def test_peer_sensor_replies_decode():
    """The replies of the public drivers, as their RSICommand writes them (std::to_string's six decimals):
    ROS-Industrial's AK and IPOC, kroshu's with its Type and Stop."""
    ros_industrial = (
        b'<Sen Type="ImFree"><AK A1="1.250000" A2="0.000000" A3="-0.500000" A4="0.000000" A5="0.000000"'
        b' A6="0.000000" /><IPOC>4208163</IPOC></Sen>'
    )
    kroshu = b'<Sen Type="KROSHU"><AK A1="0.0" A2="0" A3="0" A4="0" A5="0" A6="2.0"/><Stop>1</Stop><IPOC>7</IPOC></Sen>'
    first = decode_correction(ros_industrial)
    assert first.ipoc == 4208163 and first.digital_outputs is None and not first.stop
    assert np.allclose(np.degrees(first.axis_correction_rad), [1.25, 0, -0.5, 0, 0, 0])
    second = decode_correction(kroshu)
    assert second.stop and second.ipoc == 7 and math.degrees(second.axis_correction_rad[5]) == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("datagram", "where"),
    [
        (b"<Sen><IPOC>1</IPOC></Sen>", "one correction"),
        (
            b"<Sen><RKorr X='0' Y='0' Z='0' A='0' B='0' C='0'/><AK A1='0' A2='0' A3='0' A4='0' A5='0' A6='0'/>"
            b"<IPOC>1</IPOC></Sen>",
            "one correction",
        ),
        (b"<Sen><AK A1='0' A2='0' A3='0' A4='0' A5='0'/><IPOC>1</IPOC></Sen>", "AK.A6"),
        (b"<Sen><AK A1='0' A2='0' A3='0' A4='0' A5='0' A6='0'/><Stop>2</Stop><IPOC>1</IPOC></Sen>", "Stop"),
    ],
)
def test_bad_sensor_replies_are_input_errors(datagram, where):
    with pytest.raises(InputError) as err:
        decode_correction(datagram)
    assert where in str(err.value)


def test_correction_round_trip_and_ipoc_echo():
    c = Correction(ipoc=7, translation_m=(0.0012, -0.0005, 0.0), rotation_deg=(0.05, 0.0, -0.01), digital_outputs=1)
    datagram = encode_correction(c)
    root = ET.fromstring(datagram)
    assert root.tag == "Sen" and root.get("Type") == "ImFree"
    assert float(root.find("RKorr").get("X")) == pytest.approx(1.2)
    back = decode_correction(datagram)
    assert back.ipoc == 7 and back.digital_outputs == 1
    assert np.allclose(back.translation_m, c.translation_m, atol=1e-9)
    assert np.allclose(back.rotation_deg, c.rotation_deg, atol=1e-6)


def test_real_controller_style_message_decodes():
    """A datagram as a KUKA controller writes it (extra elements, other attribute order) decodes."""
    datagram = (
        b'<Rob Type="KUKA"><RIst X="1000.0" Y="0.0" Z="500.0" A="90.0" B="0.0" C="180.0"/>'
        b'<RSol X="1000.0" Y="0.0" Z="500.0" A="90.0" B="0.0" C="180.0"/>'
        b'<AIPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/>'
        b'<ASPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/>'
        b'<Delay D="0"/><IPOC>4208163</IPOC></Rob>'
    )
    state = decode_robot_state(datagram)
    assert state.ipoc == 4208163
    assert np.allclose(np.degrees(state.setpoint_axes_rad), [0.0, -90.0, 90.0, 0.0, 90.0, 0.0])
    assert state.T_base_setpoint[0, 3] == pytest.approx(1.0)
    (x, y, z), (a, _b, c) = T_to_xyzabc(state.T_base_tcp)
    assert (x, y, z) == pytest.approx((1.0, 0.0, 0.5))
    assert a == pytest.approx(90.0) and abs(abs(c) - 180.0) < 1e-6
    assert state.digital_outputs == {}


@pytest.mark.parametrize(
    ("datagram", "where"),
    [
        (b"<Rob><RIst X='1'/>", "not XML"),
        (b"<Sen Type='ImFree'/>", "root element"),
        (b"<Rob><RIst X='1' Y='2' Z='3' A='0' B='0'/><IPOC>1</IPOC></Rob>", "RIst.C"),
        (b"<Rob><RIst X='1' Y='2' Z='3' A='0' B='0' C='nan'/><IPOC>1</IPOC></Rob>", "not finite"),
        (b"<Rob><RIst X='a' Y='2' Z='3' A='0' B='0' C='0'/><IPOC>1</IPOC></Rob>", "not a number"),
        (b"<Rob>" + b" " * 9000 + b"</Rob>", "longer than"),
    ],
)
def test_bad_robot_datagrams_are_input_errors(datagram, where):
    with pytest.raises(InputError) as err:
        decode_robot_state(datagram)
    assert where in str(err.value)


def test_sen_without_ipoc_is_refused():
    with pytest.raises(InputError, match="IPOC"):
        decode_correction(b"<Sen><RKorr X='0' Y='0' Z='0' A='0' B='0' C='0'/></Sen>")


def test_apply_correction_rotates_about_the_tool_point_then_shifts():
    T = T_from_xyzabc([1.0, 0.0, 0.5], [0.0, 0.0, 180.0])
    out = apply_correction(T, Correction(ipoc=1, translation_m=(0.01, 0.0, -0.02), rotation_deg=(90.0, 0, 0)))
    assert np.allclose(out[:3, 3], [1.01, 0.0, 0.48])
    (_, _, _), (a, _, _) = T_to_xyzabc(out)
    assert a == pytest.approx(90.0)


def test_output_bits():
    assert output_on(0b101, 1) and not output_on(0b101, 2) and output_on(0b101, 3)
