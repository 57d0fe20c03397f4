"""The robot stream protocol, version 1 (``docs/robot-protocol.md``): message types and the frame codec.

A robot talks to ``/api/v1/robots/{id}/stream`` over one WebSocket. Text messages are JSON objects with a
``type``; binary messages are camera frames: a fixed binary prefix (magic, version, image format, header
length, sequence number, capture time), a small JSON header (odometry pose, lidar scan or frontal range,
camera pose) and the JPEG or PNG bytes. Everything here is pure: bytes and dicts in, typed values out, and a
:class:`ProtocolError` (with the error code the server sends back) for anything malformed.

Hostile input is refused here, at its mechanism: a text message is bounded in size and nesting depth before it
is typed, every number is finite (JSON's ``NaN`` and ``Infinity`` and floats that overflow are refused, so none
is ever echoed), a sequence number fits the column it is stored in, a camera is a pinhole whose principal point
lies in its image and a ``T_base_camera`` is rigid.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
)

from app.geometry.transforms import is_rigid

PROTOCOL_VERSION = 1
FRAME_MAGIC = b"INSF"
# magic, version, image format, JSON header length (bytes), sequence number, capture time (UNIX seconds)
FRAME_PREFIX = struct.Struct("!4sBBIQd")
MAX_HEADER_BYTES = 64 << 10
MAX_TEXT_BYTES = 64 << 10  # a text message (hello, telemetry, ping, command ack), UTF-8 bytes
MAX_JSON_DEPTH = 32  # nesting of arrays and objects in a text message
# Sequence numbers are stored in BIGINT columns (frame_results, detections; SQLite's INTEGER is the same 64-bit
# signed integer): a frame above this is refused before it is acknowledged, so no frame the store cannot hold
# ever becomes last_acked_seq.
MAX_SEQ = 2**63 - 1
MAX_CAPTURE_TIME_S = 32503680000.0  # 3000-01-01 UTC: capture times are UNIX seconds from 0 up to this
RIGID_TOLERANCE = 1e-5

IMAGE_FORMATS = {1: "jpeg", 2: "png"}
FORMAT_CODES = {name: code for code, name in IMAGE_FORMATS.items()}
_JPEG_START, _JPEG_END = b"\xff\xd8\xff", b"\xff\xd9"
_PNG_START, _PNG_END = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"


class ProtocolError(ValueError):
    """A message the server rejects: ``code`` is what the ``error`` message carries, ``seq`` the frame's."""

    def __init__(self, code: str, detail: str, seq: int | None = None) -> None:
        super().__init__(f"{code}: {detail}")
        self.code, self.detail, self.seq = code, detail, seq

    def to_message(self) -> dict[str, Any]:
        message: dict[str, Any] = {"type": "error", "code": self.code, "detail": self.detail}
        if self.seq is not None:
            message["seq"] = self.seq
        return message


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Odometry(_Message):
    """The robot's pose on the map floor: position (metres) and heading (radians, about z up)."""

    x_m: float
    y_m: float
    yaw_rad: float


class LidarScan(_Message):
    """A planar scan: ranges (metres, ``null`` for no return) from ``angle_min_rad`` by ``angle_increment_rad``."""

    angle_min_rad: float
    angle_increment_rad: float
    ranges_m: list[float | None] = Field(max_length=8192)


def _rigid(T: list[list[float]]) -> list[list[float]]:
    if not is_rigid(T, tol=RIGID_TOLERANCE):
        raise ValueError("must be a rigid transform: an orthonormal rotation with det +1, last row 0 0 0 1")
    return T


Matrix4 = Annotated[list[Annotated[list[float], Field(min_length=4, max_length=4)]], Field(min_length=4, max_length=4)]
RigidTransform = Annotated[Matrix4, AfterValidator(_rigid)]


class FrameHeader(_Message):
    """What travels with a frame besides the image: who sent it and where the robot and camera were."""

    robot_id: int | None = None
    odometry: Odometry | None = None
    scan: LidarScan | None = None
    frontal_range_m: float | None = Field(None, ge=0)
    T_base_camera: RigidTransform | None = None  # when the camera moves on the robot (arm, pan-tilt)


@dataclass(frozen=True)
class Frame:
    """A decoded binary frame: ``seq`` (the robot's counter, increasing), ``captured_at_s`` (UNIX seconds)."""

    seq: int
    captured_at_s: float
    image_format: str
    header: FrameHeader
    image: bytes


# --- robot -> server --------------------------------------------------------------------------------------


class CameraRef(_Message):
    """A camera registered on the server, by name."""

    name: str = Field(min_length=1, max_length=200)


class CameraModel(_Message):
    """A camera given in full (the camera JSON of CONVENTIONS.md), with its pose on the robot if known: a
    pinhole ``K`` whose principal point lies in the ``width`` x ``height`` image (checked after them)."""

    width: int = Field(gt=0, le=1 << 16)
    height: int = Field(gt=0, le=1 << 16)
    K: Annotated[list[Annotated[list[float], Field(min_length=3, max_length=3)]], Field(min_length=3, max_length=3)]
    dist: list[float] = Field(default_factory=lambda: [0.0] * 5, min_length=5, max_length=5)
    T_base_camera: RigidTransform | None = None

    @field_validator("K")
    @classmethod
    def _pinhole_in_image(cls, K: list[list[float]], info: ValidationInfo) -> list[list[float]]:
        (fx, skew, cx), (zero, fy, cy), last = K
        if not (fx > 0 and fy > 0 and skew == 0 and zero == 0 and last == [0, 0, 1]):
            raise ValueError("must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
        width, height = info.data.get("width"), info.data.get("height")
        if width is not None and height is not None and not (0 <= cx <= width and 0 <= cy <= height):
            raise ValueError(f"principal point ({cx}, {cy}) lies outside the {width} x {height} image")
        return K


def _camera_form(value: Any) -> str:
    """A hello camera is named (``{"name"}`` alone) or given in full (anything else, checked as such)."""
    return "by-name" if isinstance(value, dict) and set(value) == {"name"} else "in-full"


HelloCamera = Annotated[
    Annotated[CameraRef, Tag("by-name")] | Annotated[CameraModel, Tag("in-full")], Discriminator(_camera_form)
]


class Hello(_Message):
    """The first message: the robot, its camera (by name, in full, or the one registered for the robot),
    what it can do, and the tag size (metres) of tags outside the site's bundles."""

    type: Literal["hello"]
    v: int
    robot_id: int
    camera: HelloCamera | None = None
    capabilities: list[str] = Field(default_factory=list, max_length=64)
    tag_size_m: float | None = Field(None, gt=0)


class Telemetry(_Message):
    type: Literal["telemetry"]
    odometry: Odometry | None = None
    battery_pct: float | None = Field(None, ge=0, le=100)
    state: dict[str, Any] = Field(default_factory=dict)


class Ping(_Message):
    type: Literal["ping"]
    t: float | None = None


class CommandAck(_Message):
    """The robot has command ``id`` (it may hear one again after a reconnection: it acts on each id once)."""

    type: Literal["command_ack"]
    id: int = Field(ge=1, le=2**31 - 1)  # a row id of robot_commands (app.core.schemas.ROW_ID_MAX)


RobotMessage = Annotated[Hello | Telemetry | Ping | CommandAck, Field(discriminator="type")]
_robot_message = TypeAdapter(RobotMessage)

# --- server -> robot --------------------------------------------------------------------------------------


class GoalCommand(_Message):
    """Drive to a goal on the map (metres, radians)."""

    type: Literal["command"] = "command"
    command: Literal["goal"] = "goal"
    goal: Odometry


class VelocityCommand(_Message):
    type: Literal["command"] = "command"
    command: Literal["velocity"] = "velocity"
    linear_m_s: float
    angular_rad_s: float


class ArmCommand(_Message):
    """One arm step: ``kind`` and ``values`` as in the plan format (gripper 0/1; goto/shift x, y, z in
    millimetres and a, b, c in degrees) in ``frame``."""

    type: Literal["command"] = "command"
    command: Literal["arm"] = "arm"
    kind: Literal["gripper", "goto", "shift"]
    values: list[float] = Field(min_length=1, max_length=6)
    frame: str | None = None


class StopCommand(_Message):
    type: Literal["command"] = "command"
    command: Literal["stop"] = "stop"


Command = Annotated[GoalCommand | VelocityCommand | ArmCommand | StopCommand, Field(discriminator="command")]
command_adapter: TypeAdapter[Any] = TypeAdapter(Command)


def welcome(
    robot_id: int, last_acked_seq: int, heartbeat_s: float, max_frame_bytes: int, messages_per_s: float
) -> dict[str, Any]:
    """The server's answer to a hello: resume after ``last_acked_seq`` (-1: nothing acknowledged yet); the
    limits the robot keeps to (sequence numbers, frame size, messages a second)."""
    return {
        "type": "welcome",
        "v": PROTOCOL_VERSION,
        "robot_id": robot_id,
        "last_acked_seq": last_acked_seq,
        "heartbeat_s": heartbeat_s,
        "max_frame_bytes": max_frame_bytes,
        "max_seq": MAX_SEQ,
        "max_messages_per_s": messages_per_s,
    }


def ack(seq: int, duplicate: bool = False) -> dict[str, Any]:
    """Frame ``seq`` is queued (or was already: ``duplicate``); the robot may forget it."""
    return {"type": "ack", "seq": seq, "duplicate": duplicate}


def command(command_id: int, body: dict[str, Any]) -> dict[str, Any]:
    """Stored command ``command_id`` (``body``: a :data:`Command`, dumped) as it goes down the stream; the robot
    answers with a ``command_ack`` of the same id."""
    return {**body, "id": command_id}


def result(seq: int, kind: str, body: dict[str, Any]) -> dict[str, Any]:
    """What a worker computed from frame ``seq`` (``kind``: pose, detect, fine_goal)."""
    return {"type": "result", "seq": seq, "kind": kind, "body": body}


# --- codecs -----------------------------------------------------------------------------------------------


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number: the protocol carries finite numbers only")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text} does not fit a double: the protocol carries finite numbers only")
    return value


def _nesting_depth(value: Any) -> int:
    """How deeply arrays and objects nest in ``value`` (a scalar: 0), without recursion."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is not None:
            deepest = max(deepest, depth)
            stack.extend((child, depth + 1) for child in children)
    return deepest


def load_json(text: str | bytes) -> Any:
    """A text message's JSON: at most :data:`MAX_TEXT_BYTES`, nested at most :data:`MAX_JSON_DEPTH` deep,
    finite numbers only; anything else raises :class:`ProtocolError` (the session goes on)."""
    size = len(text.encode() if isinstance(text, str) else text)
    if size > MAX_TEXT_BYTES:
        raise ProtocolError("oversized-message", f"text message of {size} bytes exceeds {MAX_TEXT_BYTES}")
    try:
        raw = json.loads(text, parse_constant=_no_constant, parse_float=_finite_float)
    except RecursionError:  # deeper than the parser goes: deeper than any message may be
        raise ProtocolError("invalid-message", f"nested deeper than {MAX_JSON_DEPTH} levels") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ProtocolError("bad-json", f"not JSON: {exc}") from None
    except ValueError as exc:  # a non-finite number, or an integer of more digits than Python parses
        raise ProtocolError("bad-json", str(exc)) from None
    if _nesting_depth(raw) > MAX_JSON_DEPTH:
        raise ProtocolError("invalid-message", f"nested deeper than {MAX_JSON_DEPTH} levels")
    return raw


def parse_robot_message(text: str | bytes) -> Hello | Telemetry | Ping | CommandAck:
    """A robot's JSON message, typed; unknown types and bad fields raise :class:`ProtocolError` (a hello's
    camera: ``invalid-camera``, naming the field)."""
    raw = load_json(text)
    if not isinstance(raw, dict) or not isinstance(raw.get("type"), str):
        raise ProtocolError("invalid-message", "a message is a JSON object with a string 'type'")
    if raw["type"] not in ("hello", "telemetry", "ping", "command_ack"):
        raise ProtocolError("unknown-type", f"unknown message type {raw['type']!r}")
    try:
        return _robot_message.validate_python(raw)
    except ValidationError as exc:
        loc = exc.errors()[0]["loc"]
        code = "invalid-camera" if tuple(loc[:2]) == ("hello", "camera") else "invalid-message"
        raise ProtocolError(code, _first_error(exc)) from None


def parse_command(raw: dict[str, Any]) -> dict[str, Any]:
    """A command for a robot, checked and completed with its defaults (``ProtocolError`` when invalid)."""
    try:
        return command_adapter.validate_python({"type": "command", **raw}).model_dump()
    except ValidationError as exc:
        raise ProtocolError("invalid-command", _first_error(exc)) from None


_UNION_TAGS = {"by-name", "in-full"}  # pydantic's names of a union's members, not fields


def _first_error(exc: ValidationError) -> str:
    error = exc.errors()[0]
    return f"{'.'.join(str(x) for x in error['loc'] if x not in _UNION_TAGS)}: {error['msg']}"


def encode_frame(
    seq: int, captured_at_s: float, image: bytes, header: FrameHeader | dict[str, Any] | None = None
) -> bytes:
    """The binary message of one frame; the image format is read from the image's own signature."""
    header_model = header if isinstance(header, FrameHeader) else FrameHeader.model_validate(header or {})
    header_json = header_model.model_dump_json(exclude_none=True).encode()
    image_format = _sniff_format(image)
    if image_format is None:
        raise ProtocolError("corrupt-image", "the image is neither JPEG nor PNG", seq)
    prefix = FRAME_PREFIX.pack(
        FRAME_MAGIC, PROTOCOL_VERSION, FORMAT_CODES[image_format], len(header_json), seq, captured_at_s
    )
    return prefix + header_json + image


def decode_frame(message: bytes, max_frame_bytes: int) -> Frame:
    """Check and split a binary frame. Too large, bad prefix or header, or an image that is not a whole
    JPEG/PNG of the declared format raise :class:`ProtocolError` (with the sequence number once known)."""
    if len(message) > max_frame_bytes:
        raise ProtocolError("oversized-frame", f"frame of {len(message)} bytes exceeds {max_frame_bytes}")
    if len(message) < FRAME_PREFIX.size:
        raise ProtocolError("bad-header", "frame shorter than its fixed prefix")
    magic, version, format_code, header_len, seq, captured_at_s = FRAME_PREFIX.unpack_from(message)
    if magic != FRAME_MAGIC:
        raise ProtocolError("bad-header", "frame does not start with INSF")
    if version != PROTOCOL_VERSION:
        raise ProtocolError("unsupported-version", f"frame version {version}, server speaks {PROTOCOL_VERSION}", seq)
    if seq > MAX_SEQ:
        raise ProtocolError("seq-out-of-range", f"sequence number {seq} is above max_seq {MAX_SEQ}", seq)
    if format_code not in IMAGE_FORMATS:
        raise ProtocolError("bad-header", f"unknown image format code {format_code}", seq)
    if not 0.0 <= captured_at_s <= MAX_CAPTURE_TIME_S:  # NaN fails too
        raise ProtocolError("bad-header", f"capture time must be UNIX seconds in 0 .. {MAX_CAPTURE_TIME_S:.0f}", seq)
    start = FRAME_PREFIX.size
    if header_len > MAX_HEADER_BYTES or start + header_len > len(message):
        raise ProtocolError("bad-header", "header length runs past the frame", seq)
    try:  # every header field is optional: a header of length 0 is an empty one
        header = FrameHeader.model_validate_json(message[start : start + header_len] or b"{}")
    except ValidationError as exc:
        raise ProtocolError("bad-header", _first_error(exc), seq) from None
    image = bytes(message[start + header_len :])
    image_format = IMAGE_FORMATS[format_code]
    if not is_whole_image(image, image_format):
        raise ProtocolError("corrupt-image", f"not a whole {image_format.upper()} image", seq)
    return Frame(seq, captured_at_s, image_format, header, image)


def _sniff_format(image: bytes) -> str | None:
    if image.startswith(_JPEG_START):
        return "jpeg"
    if image.startswith(_PNG_START):
        return "png"
    return None


def is_whole_image(image: bytes, image_format: str) -> bool:
    """Whether ``image`` starts and ends as a JPEG/PNG does (truncated or foreign bytes fail; the worker
    that decodes it catches what only decoding can)."""
    if image_format == "jpeg":
        return image.startswith(_JPEG_START) and image.rstrip(b"\x00").endswith(_JPEG_END)
    return image.startswith(_PNG_START) and image.endswith(_PNG_END)
