"""The robot stream (WebSocket, ``docs/robot-protocol.md``) and the routes that give a robot commands.

One connection per robot: hello -> welcome (with the last acknowledged sequence, to resume after), then
binary frames (queued for the pose worker, and for the detect stream while an inspection mission of the
robot runs; each acknowledged once queued), telemetry, pings and command acks up; acks, results, commands
and errors down. A bad message gets an error and is dropped; the connection goes on. A robot over its
message rate (``app.streaming.rate_limit``: one bucket per robot, in Redis in the distributed mode) has the
excess dropped unread; one that stays over it after being told is expelled and refused for a cool-down,
before its token is checked. Commands are stored (``app.streaming.commands``): the ones that waited for the robot go
down once the stream opens.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from dataclasses import dataclass, field
from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, WebSocket, WebSocketDisconnect
from sqlalchemy import select
from sqlalchemy.ext.asyncio import AsyncSession

from app.auth.service import Role
from app.core.auth import READ, WRITE, websocket_admit
from app.core.context import ServiceContext
from app.core.database import SessionDep, get_or_404
from app.core.models import utcnow
from app.core.problems import InputError
from app.core.schemas import RowId
from app.core.transport import QueuedFrame
from app.inspection.models import InspectionMission
from app.live.topics import publish_live, robot_topic
from app.robots.camera_views import latest_frames
from app.robots.models import Robot, RobotCommand
from app.robots.schemas import CommandIn, RobotCommandOut
from app.streaming import commands, protocol
from app.streaming.rate_limit import RateLimits, create_rate_limits
from app.vision.camera import Camera
from app.vision.models import CameraRecord

log = logging.getLogger(__name__)
router = APIRouter(tags=["robots"])


class _InvalidUtf8Notice(logging.Filter):
    """uvicorn closes a text message that is not UTF-8 with 1007, as the protocol says, and logs the traceback
    of its own decode: a robot's bad input, not a fault of the server, so it is kept as one warning line."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.getMessage().startswith("Invalid UTF-8 sequence"):
            record.exc_info, record.exc_text = None, None
            record.levelno, record.levelname = logging.WARNING, "WARNING"
        return True


logging.getLogger("uvicorn.error").addFilter(_InvalidUtf8Notice())

HEARTBEAT_S = 5.0
HELLO_TIMEOUT_S = 10.0
PERSIST_EVERY_S = 1.0  # robot row (telemetry, last acknowledged sequence) written at most this often
MISSION_CHECK_S = 5.0
CLOSE_POLICY = 1008
CLOSE_TRY_AGAIN = 1013
REFUSED_HOLD_S = 1.0  # a refused robot's connection waits this long before its refusal: reconnects slow down


class StreamClosed(Exception):
    """The session ends: the protocol error ``error_code`` with ``detail`` is sent first, then the socket
    closes with 1008 (policy); a robot refused for a while hears when to retry (``retry_after_s``, in the
    error and the close reason)."""

    def __init__(self, error_code: str, detail: str, retry_after_s: float | None = None) -> None:
        super().__init__(detail)
        self.message = protocol.ProtocolError(error_code, detail).to_message()
        self.reason = ""
        if retry_after_s is not None:
            self.message["retry_after_s"] = math.ceil(retry_after_s)
            self.reason = f"{error_code}; retry after {math.ceil(retry_after_s)} s"


@dataclass
class RobotSession:
    """One robot's connection: what the hello settled and what has been acknowledged."""

    ctx: ServiceContext
    websocket: WebSocket
    robot: Robot
    camera: dict[str, Any]
    tag_size_m: float
    last_acked_seq: int
    limits: RateLimits
    send_lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    mission_id: int | None = None
    mission_checked_at: float = 0.0
    persisted_at: float = 0.0
    telemetry: dict[str, Any] = field(default_factory=dict)
    opened_at: datetime = field(default_factory=utcnow)  # before the welcome: what was sent earlier is resent

    async def send(self, message: dict[str, Any]) -> None:
        async with self.send_lock:
            try:
                await self.websocket.send_json(message)
            except RuntimeError as exc:  # closed by the server meanwhile (uvicorn closes on invalid UTF-8: 1007)
                raise WebSocketDisconnect(1006) from exc


async def _resolve_camera(session: AsyncSession, robot_id: int, hello: protocol.Hello) -> dict[str, Any]:
    """The camera JSON (plus ``T_base_camera``) for this robot's frames: given in the hello, named there, or
    the one registered for the robot."""
    if isinstance(hello.camera, protocol.CameraModel):
        given = hello.camera.model_dump()
        try:
            camera = Camera.from_json(given).to_json()
        except InputError as exc:
            raise StreamClosed("invalid-camera", str(exc)) from None
        return {**camera, "T_base_camera": given.get("T_base_camera")}
    query = select(CameraRecord).order_by(CameraRecord.id.desc()).limit(1)
    if isinstance(hello.camera, protocol.CameraRef):
        query = query.where(CameraRecord.name == hello.camera.name)
    else:
        query = query.where(CameraRecord.robot_id == robot_id)
    record = await session.scalar(query)
    if record is None or record.robot_id not in (None, robot_id):
        raise StreamClosed("no-camera", "no such camera for this robot")
    camera = {"K": record.K, "dist": record.dist, "width": record.width, "height": record.height}
    return {**camera, "T_base_camera": record.T_base_camera}


def _rate_limits(websocket: WebSocket) -> RateLimits:
    """The robots' message buckets (made with the first stream): this process's in the embedded mode, shared
    through Redis by every API process in the distributed one."""
    state = websocket.app.state
    if not hasattr(state, "robot_rate_limits"):
        ctx: ServiceContext = state.ctx
        settings = ctx.settings
        state.robot_rate_limits = create_rate_limits(
            ctx.broker, settings.key_prefix, settings.robot_messages_per_s, settings.robot_message_burst
        )
    return state.robot_rate_limits


def _resume_after(*seqs: int) -> int:
    """The last acknowledged sequence number: the highest one that can be stored (one above ``MAX_SEQ``, kept
    from before the protocol bounded it, was never stored and is forgotten)."""
    return max([-1, *(seq for seq in seqs if seq <= protocol.MAX_SEQ)])


async def _open_session(ctx: ServiceContext, websocket: WebSocket, robot_id: int) -> RobotSession:
    """Wait for the hello and answer it with the welcome."""
    try:
        text = await asyncio.wait_for(websocket.receive_text(), HELLO_TIMEOUT_S)
    except TimeoutError:
        raise StreamClosed("hello-timeout", "no hello") from None
    except KeyError:  # a binary message first
        raise StreamClosed("hello-first", "send hello first") from None
    try:
        hello = protocol.parse_robot_message(text)
    except protocol.ProtocolError as exc:
        raise StreamClosed(exc.code, exc.detail) from None
    if not isinstance(hello, protocol.Hello):
        raise StreamClosed("hello-first", "send hello first")
    if hello.v != protocol.PROTOCOL_VERSION:
        detail = f"robot speaks v{hello.v}, server v{protocol.PROTOCOL_VERSION}"
        raise StreamClosed("unsupported-version", detail)
    if hello.robot_id != robot_id:
        raise StreamClosed("wrong-robot", "hello names another robot")
    async with ctx.sessionmaker() as session:
        robot = await session.get(Robot, robot_id)
        if robot is None:
            raise StreamClosed("unknown-robot", f"no robot {robot_id}")
        camera = await _resolve_camera(session, robot_id, hello)
    last_acked = _resume_after(await ctx.frame_bus.last_acked(robot_id), int(robot.state.get("last_acked_seq", -1)))
    tag_size_m = hello.tag_size_m or ctx.settings.default_tag_size_m
    limits = _rate_limits(websocket)
    stream = RobotSession(ctx, websocket, robot, camera, tag_size_m, last_acked, limits)
    stream.telemetry = {"capabilities": hello.capabilities}
    settings = ctx.settings
    welcome = protocol.welcome(robot_id, last_acked, HEARTBEAT_S, settings.max_frame_bytes, limits.rate_per_s)
    await stream.send(welcome)
    return stream


async def _running_mission(stream: RobotSession) -> int | None:
    """The robot's running inspection mission (checked every few seconds), whose frames go to detection too."""
    now = time.monotonic()
    if now - stream.mission_checked_at > MISSION_CHECK_S:
        stream.mission_checked_at = now
        async with stream.ctx.sessionmaker() as session:
            stream.mission_id = await session.scalar(
                select(InspectionMission.id)
                .where(InspectionMission.robot_id == stream.robot.id, InspectionMission.status == "running")
                .limit(1)
            )
    return stream.mission_id


async def _persist(stream: RobotSession, force: bool = False) -> None:
    """Write the robot's last telemetry and acknowledged sequence to its row, at most once a second."""
    now = time.monotonic()
    if not force and now - stream.persisted_at < PERSIST_EVERY_S:
        return
    stream.persisted_at = now
    async with stream.ctx.sessionmaker() as session:
        robot = await session.get(Robot, stream.robot.id)
        if robot is not None:
            last_acked = max(int(robot.state.get("last_acked_seq", -1)), stream.last_acked_seq)  # never back
            robot.state = {**robot.state, **stream.telemetry, "last_acked_seq": last_acked}
            robot.last_seen_at = utcnow()
            await session.commit()


async def _on_frame(stream: RobotSession, message: bytes) -> None:
    settings = stream.ctx.settings
    frame = protocol.decode_frame(message, settings.max_frame_bytes)
    robot_id = stream.robot.id
    if frame.header.robot_id not in (None, robot_id):
        raise protocol.ProtocolError("wrong-robot", f"frame of robot {frame.header.robot_id}", frame.seq)
    if frame.seq <= stream.last_acked_seq:
        await stream.send(protocol.ack(frame.seq, duplicate=True))
        return
    mission_id = await _running_mission(stream)
    meta = {
        "seq": frame.seq,
        "captured_at_s": frame.captured_at_s,
        "received_at_s": time.time(),
        "image_format": frame.image_format,
        "header": frame.header.model_dump(exclude_none=True),
        "camera": stream.camera,
        "tag_size_m": stream.tag_size_m,
        "site_id": stream.robot.site_id,
        "mission_id": mission_id,
    }
    try:
        await stream.ctx.frame_bus.put(QueuedFrame("pose", robot_id, meta, frame.image))
        if mission_id is not None:  # for the detect worker (workers/detect.py)
            await stream.ctx.frame_bus.put(QueuedFrame("detect", robot_id, meta, frame.image))
        await stream.ctx.frame_bus.set_last_acked(robot_id, frame.seq)
    except Exception:
        log.warning("frame %s of robot %s not queued", frame.seq, robot_id, exc_info=True)
        raise protocol.ProtocolError("unavailable", "the frame queue is unreachable; resend later", frame.seq) from None
    latest_frames(stream.websocket.app.state).keep(robot_id, meta, frame.image)  # the dashboard's latest frame
    stream.last_acked_seq = frame.seq
    await stream.send(protocol.ack(frame.seq))
    await _persist(stream)


async def _on_text(stream: RobotSession, text: str) -> None:
    message = protocol.parse_robot_message(text)
    if isinstance(message, protocol.Ping):
        await stream.send({"type": "pong", "t": message.t})
    elif isinstance(message, protocol.Telemetry):
        pose = message.odometry.model_dump() if message.odometry else None
        stream.telemetry.update({"pose": pose, "battery_pct": message.battery_pct, **message.state})
        event = {"type": "robot_pose", "robot_id": stream.robot.id, **(pose or {}), "battery_pct": message.battery_pct}
        await publish_live(stream.ctx.broker, stream.ctx.settings.key_prefix, event)
        await _persist(stream)
    elif isinstance(message, protocol.CommandAck):
        async with stream.ctx.sessionmaker() as session:
            known = await commands.acknowledge(session, stream.robot.id, message.id)
        if not known:
            raise protocol.ProtocolError("unknown-command", f"no command {message.id} was sent to this robot")
    else:
        raise protocol.ProtocolError("unexpected-hello", "hello was already received")


async def _over_rate(stream: RobotSession) -> bool:
    """Whether this message is over the robot's rate: then it is dropped, the robot is told (once a second),
    and its socket is not read until the rate allows the next message. A robot that stays over it after
    being told is expelled (``StreamClosed``)."""
    verdict = await stream.limits.check(stream.robot.id)
    if verdict.admitted:
        return False
    if verdict.expelled_for_s:
        detail = f"over {stream.limits.rate_per_s:g} messages a second after {stream.limits.expel_after} notices"
        raise StreamClosed("rate-limited", detail, verdict.expelled_for_s)
    if verdict.notice is not None:
        rate = stream.limits.rate_per_s
        detail = f"over {rate:g} messages a second: {verdict.notice} dropped unread since the last notice"
        await stream.send(protocol.ProtocolError("rate-limited", detail).to_message())
    await asyncio.sleep(verdict.wait_s)
    return True


async def _receive(stream: RobotSession) -> None:
    while True:
        try:
            message = await asyncio.wait_for(stream.websocket.receive(), 3 * HEARTBEAT_S)
        except TimeoutError:
            detail = "no message for too long"
            raise StreamClosed("heartbeat-timeout", detail) from None
        if message["type"] == "websocket.disconnect":
            return
        if await _over_rate(stream):
            continue
        try:
            if message.get("bytes") is not None:
                await _on_frame(stream, message["bytes"])
            else:
                await _on_text(stream, message.get("text") or "")
        except protocol.ProtocolError as exc:
            await stream.send(exc.to_message())


async def _send_command(
    stream: RobotSession, message: dict[str, Any], seen_status: str, seen_sent_at: datetime | None
) -> None:
    """Send a stored command's ``message`` when this stream wins it (``commands.claim``): of two API
    processes or two streams of the robot, one sends it."""
    async with stream.ctx.sessionmaker() as session:
        claimed = await commands.claim(session, message["id"], seen_status, seen_sent_at)
    if claimed:
        await stream.send(message)


async def _forward(stream: RobotSession) -> None:
    """Results, commands and worker errors published for this robot go down its stream; once subscribed
    (so that a command given meanwhile is not missed), the commands that waited for the robot go first."""
    ctx = stream.ctx
    while True:
        try:
            async with ctx.broker.subscribe(robot_topic(ctx.settings.key_prefix, stream.robot.id)) as messages:
                async with ctx.sessionmaker() as session:
                    waiting = await commands.waiting(session, stream.robot.id, stream.opened_at)
                for command in waiting:
                    message = protocol.command(command.id, command.body)
                    await _send_command(stream, message, command.status, command.sent_at)
                async for message in messages:
                    if message.get("type") == "command":
                        await _send_command(stream, message, commands.QUEUED, None)
                    else:
                        await stream.send(message)
        except (asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
            raise
        except Exception:  # broker or database away: try again
            log.warning("robot %s lost its broker subscription", stream.robot.id, exc_info=True)
            await asyncio.sleep(1.0)


@router.websocket("/api/v1/robots/{robot_id}/stream")
async def robot_stream(websocket: WebSocket, robot_id: str) -> None:
    """``robot_id`` is taken as text, so that any id is answered on the socket (4401, 4403), not refused at
    the upgrade: only the robot's own token is admitted, so an admitted id is that robot's integer id."""
    ctx: ServiceContext = websocket.app.state.ctx
    refused_s = await _rate_limits(websocket).refused_for_s(int(robot_id)) if robot_id.isdecimal() else 0.0
    if refused_s > 0:  # expelled for flooding: held a moment (a coroutine's cost), then told, unread
        await asyncio.sleep(min(refused_s, REFUSED_HOLD_S))
    await websocket.accept()
    stream: RobotSession | None = None
    try:
        if refused_s > 0:
            raise StreamClosed("rate-limited", "expelled for flooding, refused for a while", refused_s)
        if await websocket_admit(websocket, Role.robot) is None:
            return
        stream = await _open_session(ctx, websocket, int(robot_id))
        tasks = [asyncio.create_task(_receive(stream)), asyncio.create_task(_forward(stream))]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        for task in done:
            if (error := task.exception()) is not None:
                raise error
    except StreamClosed as closed:
        with contextlib.suppress(Exception):
            await websocket.send_json(closed.message)
            await websocket.close(CLOSE_POLICY, closed.reason)
    except WebSocketDisconnect:
        pass
    except Exception:  # the database or the broker is away: the robot is told to come back later
        log.warning("robot %s stream ended by an unavailable service", robot_id, exc_info=True)
        with contextlib.suppress(Exception):
            await websocket.send_json(protocol.ProtocolError("unavailable", "try again later").to_message())
            await websocket.close(CLOSE_TRY_AGAIN)
    finally:
        if stream is not None:
            with contextlib.suppress(Exception):
                await _persist(stream, force=True)


@router.post(
    "/api/v1/robots/{robot_id}/commands",
    status_code=202,
    response_model=RobotCommandOut,
    dependencies=[Depends(WRITE)],
    summary="Give a robot a command (goal, velocity, arm, stop), kept until its stream carries it or it expires",
)
async def send_command(robot_id: RowId, body: CommandIn, request: Request, session: SessionDep) -> RobotCommand:
    """Stored ``queued``, then published on the robot's topic: whichever API process holds the robot's stream
    sends it down now; a robot that is offline gets it when it connects, unless it expired first."""
    await get_or_404(session, Robot, robot_id, "robot")
    command = await commands.store(session, robot_id, body.model_dump(exclude={"expires_in_s"}), body.expires_in_s)
    ctx: ServiceContext = request.app.state.ctx
    try:
        await ctx.broker.publish(
            robot_topic(ctx.settings.key_prefix, robot_id), protocol.command(command.id, command.body)
        )
    except Exception:  # stored: the stream sends it once it subscribes again, or when the robot reconnects
        log.warning("command %s of robot %s not published", command.id, robot_id, exc_info=True)
    return command


@router.get(
    "/api/v1/robots/{robot_id}/commands",
    response_model=list[RobotCommandOut],
    dependencies=[Depends(READ)],
    summary="A robot's commands, newest first: queued, sent, acknowledged by the robot, or expired",
)
async def list_commands(
    robot_id: RowId, session: SessionDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> list[RobotCommand]:
    await get_or_404(session, Robot, robot_id, "robot")
    return await commands.recent(session, robot_id, limit)
