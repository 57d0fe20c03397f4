"""The robot gateway over the broker: its service side, and the achiever's client of it.

:class:`GatewayService` runs next to the :class:`~workers.gateway.kuka.KukaRsiGateway` that drives one
robot, in the gateway process (or in the embedded achiever worker): it executes the commands that arrive
on ``gateway.<robot_id>.commands``, obeys ``gateway.<robot_id>.control`` (emergency stop, release) and
publishes its state on ``gateway.<robot_id>.status`` (:mod:`app.robots.gateway_bus`).

:class:`BrokerGateway` is the achiever's ``Gateway`` (``app.assembly.achiever``) in another process: its
methods are synchronous, as the achiever's loop wants, so a command goes out through an ordered outbox
and ``status`` answers from a table a subscriber keeps up to date. A command the gateway does not know
``lost_after_s`` after it was sent (the message was lost, or the gateway restarted) counts as stopped:
the run pauses instead of waiting for ever. Its tables keep every running command and the latest
``keep_finished`` finished ones, so a long-lived achiever does not grow them without end.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from typing import Any

import numpy as np

from app.core.broker import Broker
from app.core.problems import ConflictError, InputError
from app.robots.estop_latch import LatchReader
from app.robots.gateway_bus import (
    ESTOP,
    RELEASE,
    STATUS_HISTORY,
    commands_topic,
    control_topic,
    gripper_command,
    move_command,
    state_message,
    status_topic,
)
from workers.gateway.control import ObeyedLatch
from workers.gateway.kuka import KukaRsiGateway

log = logging.getLogger(__name__)

LATCH_RECHECK_S = 1.0
"""How often a gateway reads its robot's stored emergency-stop latch again, seconds."""


def apply_control(gateway: KukaRsiGateway, message: dict[str, Any], latch: ObeyedLatch | None = None) -> None:
    """Obey one control message: ``estop`` holds the robot, ``release`` accepts commands again; with
    ``latch``, only when the latch event it carries is newer than the one obeyed (:class:`ObeyedLatch`)."""
    action, event_id = message.get("action"), message.get("event_id")
    if event_id is not None and not isinstance(event_id, int):
        log.warning("ignored gateway control message %r", message)
        return
    if latch is not None and not latch.take(event_id):
        return
    if action == ESTOP:
        log.warning("emergency stop")
        gateway.emergency_stop()
    elif action == RELEASE:
        log.warning("emergency stop released")
        gateway.reset_emergency_stop()
    else:
        log.warning("ignored gateway control message %r", message)


async def _recheck_latch(gateway: KukaRsiGateway, read: LatchReader, latch: ObeyedLatch, every_s: float) -> None:
    """Read the stored latch every ``every_s`` seconds: a control message the broker lost is made good, and a
    stored stop holds even over a release that names no event (only a logged release clears it)."""
    while True:
        await asyncio.sleep(every_s)
        try:
            stored = await read()
        except Exception as exc:  # the database away for a while: the topic still reaches the gateway
            log.warning("the emergency stop latch could not be read again: %s", exc)
            continue
        if stored.get("action") == ESTOP and not gateway.estopped:
            log.warning("emergency stop: the stored latch holds")
            gateway.emergency_stop()
        apply_control(gateway, stored, latch)


async def follow_control(
    broker: Broker,
    prefix: str,
    robot_id: int,
    gateway: KukaRsiGateway,
    subscribed: asyncio.Event | None = None,
    stored_latch: LatchReader | None = None,
    recheck_s: float = LATCH_RECHECK_S,
) -> None:
    """Obey robot ``robot_id``'s control topic until cancelled; ``subscribed`` is set once it listens.

    With ``stored_latch`` (``app.robots.estop_latch.stored_latch``) the gateway comes up as the latch
    stands: once it listens (so no stop falls between the two), and before ``subscribed`` is set, it
    obeys the stored latch, and reads it again every ``recheck_s`` seconds; the newest event wins. A latch
    that cannot be read at the start stops the robot (fail-safe) until a release comes."""
    latch = ObeyedLatch()
    async with broker.subscribe(control_topic(prefix, robot_id)) as messages:
        recheck = None
        if stored_latch is not None:
            try:
                apply_control(gateway, await stored_latch(), latch)
            except Exception as exc:
                log.error("robot %s: the emergency stop latch cannot be read (%s); stopping", robot_id, exc)
                gateway.emergency_stop()
            recheck = asyncio.create_task(_recheck_latch(gateway, stored_latch, latch, recheck_s))
        if subscribed is not None:
            subscribed.set()
        try:
            async for message in messages:
                apply_control(gateway, message, latch)
        finally:
            if recheck is not None:
                recheck.cancel()
                await asyncio.gather(recheck, return_exceptions=True)


class GatewayService:
    """Answers robot ``robot_id``'s gateway topics with ``gateway``; see the module docstring."""

    def __init__(
        self,
        broker: Broker,
        prefix: str,
        robot_id: int,
        gateway: KukaRsiGateway,
        heartbeat_s: float = 0.05,
        stored_latch: LatchReader | None = None,
    ) -> None:
        self.broker = broker
        self.prefix = prefix
        self.robot_id = robot_id
        self.gateway = gateway
        self.heartbeat_s = heartbeat_s
        self.stored_latch = stored_latch  # the robot's emergency stop as stored (see follow_control)
        self._gateway_ids: dict[int, int | None] = {}  # command id on the bus -> the gateway's (None: refused)
        self._errors: dict[int, str] = {}

    def execute(self, command: dict[str, Any]) -> None:
        """Start one command; a refused one (limits, emergency stop, malformed) is recorded stopped with
        why. A command id seen before is not executed again."""
        try:
            command_id = int(command["command_id"])
        except (KeyError, TypeError, ValueError):
            log.warning("ignored a gateway command without a command_id: %r", command)
            return
        if command_id in self._gateway_ids:
            return
        try:
            if command.get("kind") == "move":
                speed = command.get("speed_m_s")
                gateway_id = self.gateway.move_to(
                    np.asarray(command["T_base_tcp"], dtype=float).reshape(4, 4),
                    None if speed is None else float(speed),
                )
            elif command.get("kind") == "gripper":
                gateway_id = self.gateway.set_gripper(bool(command["closed"]))
            else:
                raise InputError.at("Gateway command refused", f"unknown kind {command.get('kind')!r}", "kind")
        except (InputError, ConflictError, KeyError, TypeError, ValueError) as exc:
            gateway_id = None
            self._errors[command_id] = str(exc) or type(exc).__name__
        self._gateway_ids[command_id] = gateway_id
        for old in list(self._gateway_ids)[: -2 * STATUS_HISTORY]:
            self._gateway_ids.pop(old)
            self._errors.pop(old, None)

    def state(self) -> dict[str, Any]:
        """The state message: the latest commands' status, the emergency stop, the tool pose."""
        latest = list(self._gateway_ids.items())[-STATUS_HISTORY:]  # what the message carries
        commands = {
            command_id: "stopped" if gateway_id is None else str(self.gateway.status(gateway_id))
            for command_id, gateway_id in latest
        }
        robot = self.gateway.robot_state()
        return state_message(commands, self._errors, self.gateway.estopped, None if robot is None else robot.T_base_tcp)

    async def publish_state(self) -> None:
        await self.broker.publish(status_topic(self.prefix, self.robot_id), self.state())

    async def _commands(self) -> None:
        async with self.broker.subscribe(commands_topic(self.prefix, self.robot_id)) as messages:
            async for command in messages:
                self.execute(command)
                await self.publish_state()

    async def _heartbeat(self) -> None:
        while True:
            await self.publish_state()
            await asyncio.sleep(self.heartbeat_s)

    async def serve(self) -> None:
        """Answer commands, control and status until cancelled: commands only once the gateway obeys its
        control topic and the stored latch, so a gateway that comes up stopped moves nothing before."""
        listening = asyncio.Event()
        control = follow_control(self.broker, self.prefix, self.robot_id, self.gateway, listening, self.stored_latch)
        tasks = [asyncio.create_task(control)]
        waiting = asyncio.create_task(listening.wait())
        try:
            await asyncio.wait([waiting, tasks[0]], return_when=asyncio.FIRST_COMPLETED)
            tasks += [asyncio.create_task(self._commands()), asyncio.create_task(self._heartbeat())]
            await asyncio.gather(*tasks)
        finally:
            for task in [waiting, *tasks]:
                task.cancel()
            await asyncio.gather(waiting, *tasks, return_exceptions=True)


class BrokerGateway:
    """The achiever's ``Gateway`` for robot ``robot_id`` over the broker; use as an async context manager
    inside the event loop that runs the achiever."""

    def __init__(
        self,
        broker: Broker,
        prefix: str,
        robot_id: int,
        lost_after_s: float = 3.0,
        keep_finished: int = STATUS_HISTORY,
    ) -> None:
        self.broker = broker
        self.prefix = prefix
        self.robot_id = robot_id
        self.lost_after_s = lost_after_s
        self.keep_finished = keep_finished
        self.errors: dict[int, str] = {}  # command id -> why the gateway stopped or refused it
        self.estopped = False
        self.T_base_tcp: np.ndarray | None = None  # the robot's tool pose as the gateway last reported it
        self._status: dict[int, str] = {}  # in the order sent
        self._sent_at_s: dict[int, float] = {}  # of the running commands
        self._last_id = 0
        self._outbox: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
        self._heard = asyncio.Event()
        self._stack = contextlib.AsyncExitStack()
        self._tasks: list[asyncio.Task[None]] = []

    async def __aenter__(self) -> BrokerGateway:
        states = await self._stack.enter_async_context(self.broker.subscribe(status_topic(self.prefix, self.robot_id)))
        self._tasks = [asyncio.create_task(self._listen(states)), asyncio.create_task(self._send())]
        return self

    async def __aexit__(self, *exc: object) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        await self._stack.aclose()

    async def wait_for_gateway(self, timeout_s: float) -> None:
        """Return once the gateway has been heard (``TimeoutError`` after ``timeout_s``)."""
        await asyncio.wait_for(self._heard.wait(), timeout_s)

    # ---- the Gateway protocol ----------------------------------------------------------------------
    def move_to(self, T_base_tcp: np.ndarray, speed_m_s: float | None = None) -> int:
        command_id = self._new_id()
        self._outbox.put_nowait(move_command(command_id, T_base_tcp, speed_m_s))
        return command_id

    def set_gripper(self, closed: bool) -> int:
        command_id = self._new_id()
        self._outbox.put_nowait(gripper_command(command_id, closed))
        return command_id

    def status(self, command_id: int) -> str:
        """``running``, ``done`` or ``stopped``; ``KeyError`` for an id this client never sent (or one
        finished before the latest ``keep_finished``)."""
        return self._status[command_id]

    # ---- plumbing --------------------------------------------------------------------------------
    def _new_id(self) -> int:
        """Increasing microsecond stamps: unique for this robot across restarts of the sender."""
        self._last_id = max(self._last_id + 1, time.time_ns() // 1000)
        self._status[self._last_id] = "running"
        self._sent_at_s[self._last_id] = time.monotonic()
        return self._last_id

    async def _send(self) -> None:
        topic = commands_topic(self.prefix, self.robot_id)
        while True:
            await self.broker.publish(topic, await self._outbox.get())

    def take_state(self, message: dict[str, Any]) -> None:
        """Update the status table from one of the gateway's state messages."""
        reported = {int(i): str(s) for i, s in message.get("commands", {}).items()}
        errors = {int(i): str(e) for i, e in message.get("errors", {}).items()}
        now = time.monotonic()
        for command_id in list(self._sent_at_s):
            if command_id in reported:
                self._status[command_id] = reported[command_id]
                if command_id in errors:
                    self.errors[command_id] = errors[command_id]
            elif now - self._sent_at_s[command_id] > self.lost_after_s:
                self._status[command_id] = "stopped"
                self.errors[command_id] = "the gateway does not know this command (lost, or the gateway restarted)"
            if self._status[command_id] != "running":
                del self._sent_at_s[command_id]
        self._forget_finished()
        self.estopped = bool(message.get("estopped"))
        pose = message.get("T_base_tcp")
        self.T_base_tcp = None if pose is None else np.asarray(pose, dtype=float)
        self._heard.set()

    def _forget_finished(self) -> None:
        """Drop all but the latest ``keep_finished`` finished commands."""
        finished = [i for i in self._status if i not in self._sent_at_s]
        for command_id in finished[: max(0, len(finished) - self.keep_finished)]:
            del self._status[command_id]
            self.errors.pop(command_id, None)

    async def _listen(self, states: Any) -> None:
        async for message in states:
            self.take_state(message)
