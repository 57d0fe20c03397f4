"""A bounded protocol fuzz (``bench.protocol_fuzz``, whose ten-minute run is the benchmark): random and mutated
messages on three connections of one robot, beside a good robot streaming; no traceback in the server's
log, no stuck stream, and every result of the good robot delivered."""

from __future__ import annotations

import asyncio
import logging
import random
import time

from bench.protocol_fuzz import fuzz_connection, fuzz_messages, pong_on_a_fresh_connection
from sim.robot_client import WALL_TAG_SIZE_M, RobotClient
from tests.streaming.stack import CAMERA, seed, serve
from tests.streaming.test_hostile_protocol import server_log

MESSAGES_PER_CONNECTION = 400


def test_the_fuzz_is_seeded_and_hostile() -> None:
    jpeg = b"\xff\xd8\xff" + bytes(100) + b"\xff\xd9"
    first = [m for _, m in zip(range(2000), fuzz_messages(random.Random(3), 1, CAMERA.to_json(), jpeg), strict=False)]
    again = [m for _, m in zip(range(2000), fuzz_messages(random.Random(3), 1, CAMERA.to_json(), jpeg), strict=False)]
    assert first == again
    assert {type(m) for m in first} == {str, bytes, bytearray}  # text, frames and invalid UTF-8


async def test_fuzzed_connections_beside_a_good_robot(deployment, wall_frames, caplog) -> None:
    settings = deployment.model_copy(update={"robot_messages_per_s": 1e9})  # every message is parsed
    seeded = await seed(settings)
    (good, fuzzed), (good_token, fuzzed_token) = seeded.robot_ids, seeded.robot_tokens
    frames = [jpeg for jpeg, _ in wall_frames]
    with serve(settings) as server, server_log(caplog):
        robot = await RobotClient(server.url, good, good_token, CAMERA.to_json(), WALL_TAG_SIZE_M).start()
        until = time.monotonic() + 120
        fuzzing = [
            fuzz_connection(
                server.url, fuzzed, fuzzed_token, CAMERA.to_json(), frames[0], i, until, MESSAGES_PER_CONNECTION
            )
            for i in range(3)
        ]
        heard, _ = await asyncio.gather(asyncio.gather(*fuzzing), robot.stream(frames, 2.0, 4.0))
        deadline = time.monotonic() + 60
        while len(robot.record.results) < robot.frames_sent:
            assert time.monotonic() < deadline, "the good robot's results were not all delivered"
            await asyncio.sleep(0.1)
        answered = await pong_on_a_fresh_connection(server.url, fuzzed, fuzzed_token, CAMERA.to_json())
        await robot.close()
    assert [h["sent"] for h in heard] == [MESSAGES_PER_CONNECTION] * 3
    errors = {key for h in heard for key in h if key not in ("sent",) and not key.startswith("close")}
    assert {"bad-json", "invalid-message", "bad-header"} <= errors  # the fuzz reached the parser
    closes = {key for h in heard for key in h if key.startswith("close")}
    # the documented closes only; 1006 (no close frame) when the server closed while the fuzzer still sent, so
    # that unread bytes made its TCP reset the connection
    assert closes <= {"close 1000", "close 1006", "close 1007", "close 1008", "close 1009"}
    assert answered  # no stream stuck
    assert sorted(robot.record.results) == list(range(robot.frames_sent))
    logged = [r for r in caplog.records if (r.exc_info or r.exc_text) and r.levelno >= logging.INFO]
    tracebacks = [logging.Formatter().format(r) for r in logged]
    assert tracebacks == []
