"""Robot protocol fuzz: random and mutated messages on several connections, beside a good robot.

    python -m bench.protocol_fuzz --seconds 600 --connections 4 [--seed N] --json

Starts ``insitu serve --embedded`` (``bench.load.embedded_server``, its rate limit out of reach so that every
message is parsed) and, for ``seconds``, a good robot streams tag-wall frames at 2 fps while ``connections``
sockets of a second robot send what :func:`fuzz_messages` makes: random bytes and text, valid messages with a
field replaced by a hostile value (huge, negative, non-finite, wrong type, deeply nested), frames with flipped
bytes, truncated, or with a random sequence number and header, and now and then text that is not UTF-8. A
socket the server closes is opened again. Passes when the server's log holds no traceback, the fuzzed robot
still gets a pong on a fresh connection (no stuck stream), and the good robot heard the result of every frame
it sent. ``tests/streaming/test_protocol_fuzz.py`` runs a short, bounded version of the same.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import sys
import tempfile
import time
from collections.abc import Iterator
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed
from websockets.frames import Frame, Opcode

from app.streaming import protocol

HOSTILE_VALUES: tuple[Any, ...] = (
    None,
    True,
    -1,
    0,
    2**31,
    2**63,
    2**64 + 1,
    1e308,
    -1e308,
    "",
    "x" * 5000,
    [],
    {},
    [[[[[[[[1]]]]]]]],
    {"K": [[1, 2], [3]]},
)
NON_FINITE = ("NaN", "Infinity", "-Infinity", "1e400")


def _valid_messages(robot_id: int, camera: dict[str, Any]) -> list[dict[str, Any]]:
    odometry = {"x_m": 1.0, "y_m": 2.0, "yaw_rad": 0.5}
    return [
        {"type": "hello", "v": 1, "robot_id": robot_id, "camera": camera, "tag_size_m": 0.16},
        {"type": "telemetry", "odometry": odometry, "battery_pct": 80.0, "state": {"mode": "inspect"}},
        {"type": "ping", "t": 1765500000.0},
        {"type": "command_ack", "id": 1},
    ]


def _mutate_json(rng: random.Random, message: dict[str, Any]) -> str:
    """``message`` with one field (or one field inside a field) replaced by a hostile value, as JSON text."""
    message = json.loads(json.dumps(message))
    target = message
    while True:
        key = rng.choice(list(target))
        if isinstance(target[key], dict) and target[key] and rng.random() < 0.5:
            target = target[key]
            continue
        break
    if rng.random() < 0.2:
        return json.dumps(message).replace(json.dumps(target[key]), rng.choice(NON_FINITE), 1)
    target[key] = rng.choice(HOSTILE_VALUES)
    return json.dumps(message)


def _mutate_frame(rng: random.Random, frame: bytes) -> bytes:
    kind = rng.randrange(4)
    if kind == 0:  # bytes flipped in the prefix and header
        mutated = bytearray(frame)
        for _ in range(rng.randint(1, 6)):
            mutated[rng.randrange(min(len(mutated), 200))] = rng.randrange(256)
        return bytes(mutated)
    if kind == 1:  # truncated
        return frame[: rng.randrange(len(frame))]
    if kind == 2:  # a random sequence number and capture time
        seq, captured_at_s = rng.randrange(2**64), rng.choice([0.0, -1.0, 1e300, float("nan"), 1765500000.0])
        prefix = protocol.FRAME_PREFIX.pack(b"INSF", 1, 1, 0, seq, captured_at_s)
        return prefix + frame[protocol.FRAME_PREFIX.size :]
    header = _mutate_json(rng, {"odometry": {"x_m": 1.0, "y_m": 0.0, "yaw_rad": 0.0}, "frontal_range_m": 1.0})
    body = header.encode()
    return protocol.FRAME_PREFIX.pack(b"INSF", 1, 1, len(body), rng.randrange(2**20), 1.0) + body + frame[26:]


def fuzz_messages(rng: random.Random, robot_id: int, camera: dict[str, Any], jpeg: bytes) -> Iterator[str | bytes]:
    """An endless stream of hostile messages (``str``: text, ``bytes``: binary; ``Frame``-worthy invalid UTF-8
    comes as a ``bytearray``, which :func:`send` sends as a text frame unchecked)."""
    valid = _valid_messages(robot_id, camera)
    frame = protocol.encode_frame(0, 1.0, jpeg)
    while True:
        kind = rng.randrange(8)
        if kind == 0:
            yield bytes(rng.randrange(256) for _ in range(rng.randrange(300)))
        elif kind == 1:
            yield "".join(chr(rng.randrange(32, 0x2FFF)) for _ in range(rng.randrange(200)))
        elif kind in (2, 3):
            yield _mutate_json(rng, rng.choice(valid))
        elif kind in (4, 5):
            yield _mutate_frame(rng, frame)
        elif kind == 6:
            depth = rng.choice([40, 1000, 30000])
            yield '{"type": "telemetry", "state": ' + '{"a": ' * depth + "1" + "}" * (depth + 1)
        else:
            yield bytearray(b'{"type": "ping", "t": "\xff\xfe"}') if rng.random() < 0.1 else json.dumps(valid[2])


async def send(socket: ClientConnection, message: str | bytes | bytearray) -> None:
    if isinstance(message, bytearray):  # invalid UTF-8 in a text frame, which the client would refuse
        socket.protocol.send_frame(Frame(Opcode.TEXT, bytes(message)))
        socket.send_data()
        return
    await socket.send(message)


async def fuzz_connection(
    url: str, robot_id: int, token: str, camera: dict[str, Any], jpeg: bytes, seed: int, until: float, count: int
) -> dict[str, int]:
    """One fuzzing client: hello (or not), then up to ``count`` hostile messages until ``until`` (monotonic),
    reconnecting whenever the server closes; what it heard, by error code or type, and close code."""
    rng = random.Random(seed)
    messages = fuzz_messages(rng, robot_id, camera, jpeg)
    heard: dict[str, int] = {}
    sent = 0
    ws_url = url.replace("http", "ws", 1) + f"/api/v1/robots/{robot_id}/stream"
    while sent < count and time.monotonic() < until:
        async with connect(ws_url, additional_headers={"Authorization": f"Bearer {token}"}, max_size=None) as socket:

            async def listen(socket: ClientConnection = socket) -> None:
                async for raw in socket:
                    message = json.loads(raw)
                    key = message.get("code", message.get("type"))
                    heard[key] = heard.get(key, 0) + 1

            listening = asyncio.create_task(listen())
            try:
                if rng.random() < 0.9:
                    await socket.send(json.dumps(_valid_messages(robot_id, camera)[0]))
                while sent < count and time.monotonic() < until:
                    await send(socket, next(messages))
                    sent += 1
                    await asyncio.sleep(0)
            except ConnectionClosed:
                pass
            await asyncio.sleep(0.05)
            listening.cancel()
        key = f"close {socket.close_code}"
        heard[key] = heard.get(key, 0) + 1
    return {"sent": sent, **heard}


async def pong_on_a_fresh_connection(url: str, robot_id: int, token: str, camera: dict[str, Any]) -> bool:
    """Whether the robot, connecting anew after the fuzz, is welcomed and answered: no stream is stuck."""
    ws_url = url.replace("http", "ws", 1) + f"/api/v1/robots/{robot_id}/stream"
    async with connect(ws_url, additional_headers={"Authorization": f"Bearer {token}"}) as socket:
        await socket.send(json.dumps(_valid_messages(robot_id, camera)[0]))
        await socket.send(json.dumps({"type": "ping", "t": 7.0}))
        while True:
            message = json.loads(await asyncio.wait_for(socket.recv(), 10))
            if message["type"] == "pong":
                return message["t"] == 7.0


async def _fuzz(seconds: float, connections: int, seed: int) -> dict[str, Any]:
    import httpx

    from bench.load import CAMERA, _make_robots, embedded_server
    from sim.robot_client import WALL_TAG_SIZE_M, RobotClient, tag_wall_frames

    frames = [jpeg for jpeg, _ in tag_wall_frames(CAMERA, 6, seed=seed)]
    with tempfile.TemporaryFile("w+") as log, embedded_server(log) as target:
        async with httpx.AsyncClient(
            base_url=target.url, headers={"Authorization": f"Bearer {target.admin_token}"}
        ) as http:
            (good, fuzzed), _ = await _make_robots(http, 2)
        robot = await RobotClient(target.url, good[0], good[1], CAMERA.to_json(), WALL_TAG_SIZE_M).start()
        until = time.monotonic() + seconds
        fuzzing = [
            fuzz_connection(target.url, fuzzed[0], fuzzed[1], CAMERA.to_json(), frames[0], seed + i, until, 10**9)
            for i in range(connections)
        ]
        heard, _ = await asyncio.gather(asyncio.gather(*fuzzing), robot.stream(frames, 2.0, seconds))
        deadline = time.monotonic() + 30
        while len(robot.record.results) < robot.frames_sent and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        fresh = await pong_on_a_fresh_connection(target.url, fuzzed[0], fuzzed[1], CAMERA.to_json())
        await robot.close()
        log.seek(0)  # the server's log (stderr), to its end
        tracebacks = log.read().split("Traceback (most recent call last):")[1:]
    return {
        "seconds": seconds,
        "server_log_tracebacks": len(tracebacks),
        "first_traceback": tracebacks[0][-2000:] if tracebacks else None,
        "connections": heard,
        "good_frames_sent": robot.frames_sent,
        "good_results": len(robot.record.results),
        "fuzzed_robot_answered_afresh": fresh,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.protocol_fuzz", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--connections", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    import os

    os.environ["INSITU_ROBOT_MESSAGES_PER_S"] = "1e9"  # every message parsed, none dropped by the limit
    result = asyncio.run(_fuzz(args.seconds, args.connections, args.seed))
    print(json.dumps(result, indent=2) if args.json else result)
    ok = (
        result["fuzzed_robot_answered_afresh"]
        and result["good_results"] == result["good_frames_sent"]
        and result["server_log_tracebacks"] == 0
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
