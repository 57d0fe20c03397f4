"""The stream protocol's codec: frames round-trip; every malformed message is a ProtocolError with its code."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from app.streaming import protocol

JPEG = cv2.imencode(".jpg", np.full((48, 64), 128, np.uint8))[1].tobytes()
PNG = cv2.imencode(".png", np.full((48, 64), 128, np.uint8))[1].tobytes()


def _code(call) -> tuple[str, int | None]:
    with pytest.raises(protocol.ProtocolError) as caught:
        call()
    return caught.value.code, caught.value.seq


@pytest.mark.parametrize(("image", "image_format"), [(JPEG, "jpeg"), (PNG, "png")])
def test_a_frame_round_trips(image: bytes, image_format: str) -> None:
    header = {
        "robot_id": 7,
        "odometry": {"x_m": 1.5, "y_m": -2.0, "yaw_rad": 0.25},
        "scan": {"angle_min_rad": -1.0, "angle_increment_rad": 0.5, "ranges_m": [1.0, None, 2.5, 3.0, 4.0]},
        "frontal_range_m": 0.8,
        "T_base_camera": np.eye(4).tolist(),
    }
    message = protocol.encode_frame(2**40 + 3, 1765500000.125, image, header)
    frame = protocol.decode_frame(message, 1 << 20)
    assert (frame.seq, frame.captured_at_s, frame.image_format, frame.image) == (
        2**40 + 3,
        1765500000.125,
        image_format,
        image,
    )
    assert frame.header.model_dump(exclude_none=True) == header
    assert len(message) == protocol.FRAME_PREFIX.size + len(json.dumps(header, separators=(",", ":"))) + len(image)


def test_malformed_frames_are_named() -> None:
    good = protocol.encode_frame(5, 0.0, JPEG)
    assert _code(lambda: protocol.decode_frame(good, len(good) - 1)) == ("oversized-frame", None)
    assert _code(lambda: protocol.decode_frame(good[:10], 1 << 20)) == ("bad-header", None)
    assert _code(lambda: protocol.decode_frame(b"XXXX" + good[4:], 1 << 20)) == ("bad-header", None)
    assert _code(lambda: protocol.decode_frame(good[:4] + b"\x09" + good[5:], 1 << 20)) == ("unsupported-version", 5)
    assert _code(lambda: protocol.decode_frame(good[:5] + b"\x02" + good[6:], 1 << 20)) == ("corrupt-image", 5)
    assert _code(lambda: protocol.decode_frame(good[:-30], 1 << 20)) == ("corrupt-image", 5)
    long_header = good[:6] + (10**6).to_bytes(4, "big") + good[10:]
    assert _code(lambda: protocol.decode_frame(long_header, 1 << 20)) == ("bad-header", 5)
    bad_header = protocol.FRAME_PREFIX.pack(b"INSF", 1, 1, 12, 6, 0.0) + b'{"seq": "x"}' + JPEG
    assert _code(lambda: protocol.decode_frame(bad_header, 1 << 20)) == ("bad-header", 6)
    assert _code(lambda: protocol.encode_frame(1, 0.0, b"GIF89a...")) == ("corrupt-image", 1)


def test_robot_messages_parse_or_say_why_not() -> None:
    hello = protocol.parse_robot_message(
        json.dumps({"type": "hello", "v": 1, "robot_id": 3, "camera": {"name": "front"}, "tag_size_m": 0.1})
    )
    assert isinstance(hello, protocol.Hello) and isinstance(hello.camera, protocol.CameraRef)
    assert hello.camera.name == "front"
    full = protocol.parse_robot_message(
        json.dumps(
            {"type": "hello", "v": 1, "robot_id": 3, "camera": {"K": np.eye(3).tolist(), "width": 64, "height": 48}}
        )
    )
    assert isinstance(full.camera, protocol.CameraModel) and full.camera.dist == [0.0] * 5
    telemetry = protocol.parse_robot_message('{"type": "telemetry", "odometry": {"x_m": 1, "y_m": 2, "yaw_rad": 3}}')
    assert isinstance(telemetry, protocol.Telemetry) and telemetry.odometry.y_m == 2.0
    assert _code(lambda: protocol.parse_robot_message("{oops")) == ("bad-json", None)
    assert _code(lambda: protocol.parse_robot_message("[1, 2]")) == ("invalid-message", None)
    assert _code(lambda: protocol.parse_robot_message('{"type": "dance"}')) == ("unknown-type", None)
    assert _code(lambda: protocol.parse_robot_message('{"type": "hello", "v": 1}')) == ("invalid-message", None)
    assert _code(lambda: protocol.parse_robot_message('{"type": "telemetry", "battery_pct": 150}')) == (
        "invalid-message",
        None,
    )


def test_commands_are_checked_and_completed() -> None:
    assert protocol.parse_command({"command": "stop"}) == {"type": "command", "command": "stop"}
    arm = protocol.parse_command({"command": "arm", "kind": "goto", "values": [100, 200, 300, 0, 90, 0]})
    assert arm["values"] == [100.0, 200.0, 300.0, 0.0, 90.0, 0.0] and arm["frame"] is None
    assert _code(lambda: protocol.parse_command({"command": "velocity", "linear_m_s": 1.0})) == (
        "invalid-command",
        None,
    )
    assert _code(lambda: protocol.parse_command({"command": "warp"})) == ("invalid-command", None)
