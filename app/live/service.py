"""The live feed of one API process: listens to the live topic, keeps the board, fans events out locally.

Dashboards of this process subscribe to the feed (not each to the broker), so fifty dashboards cost one
broker subscription. The board is seeded from the database at start (each robot's telemetry and latest
pose result), so a restarted API answers polls at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections.abc import AsyncIterator
from typing import Any

from sqlalchemy import func, select

from app.core.broker import MemoryBroker
from app.core.context import ServiceContext
from app.live.board import LiveBoard, event_key
from app.live.topics import live_topic
from app.robots.models import FrameResult, Robot

log = logging.getLogger(__name__)
_LOCAL_TOPIC = "live"
_RESUBSCRIBE_S = 1.0


class LiveFeed:
    def __init__(self, ctx: ServiceContext) -> None:
        self.ctx = ctx
        self.board = LiveBoard()
        self.local = MemoryBroker()
        self._rendered: tuple[int, bytes] = (-1, b"")
        self._task: asyncio.Task[None] | None = None
        self._subscribed = asyncio.Event()

    @classmethod
    async def start(cls, ctx: ServiceContext) -> LiveFeed:
        feed = cls(ctx)
        with contextlib.suppress(Exception):  # a database away at start only leaves the board empty
            await feed.seed()
        feed._task = asyncio.create_task(feed._listen(), name="live-feed")
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(feed._subscribed.wait(), 3)
        return feed

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
        await self.local.close()

    async def seed(self) -> None:
        async with self.ctx.sessionmaker() as session:
            for robot in await session.scalars(select(Robot)):
                if robot.state.get("pose") is not None:
                    self.board.apply({"type": "robot_pose", "robot_id": robot.id, **robot.state["pose"]})
            newest = (
                select(FrameResult.robot_id, func.max(FrameResult.frame_seq).label("seq"))
                .where(FrameResult.kind == "pose")
                .group_by(FrameResult.robot_id)
                .subquery()
            )
            rows = await session.scalars(
                select(FrameResult).join(
                    newest, (FrameResult.robot_id == newest.c.robot_id) & (FrameResult.frame_seq == newest.c.seq)
                )
            )
            for row in rows:
                self.board.apply(
                    {"type": "tag_poses", "robot_id": row.robot_id, "seq": row.frame_seq, "body": row.body}
                )

    async def _listen(self) -> None:
        topic = live_topic(self.ctx.settings.key_prefix)
        while True:
            try:
                async with self.ctx.broker.subscribe(topic) as events:
                    self._subscribed.set()
                    async for event in events:
                        self.board.apply(event)
                        if event_key(event) is not None:  # subscribers get every event, late ones too
                            await self.local.publish(_LOCAL_TOPIC, event)
            except asyncio.CancelledError:
                raise
            except Exception:  # broker away: keep the board, subscribe again
                log.warning("live feed lost the broker; resubscribing", exc_info=True)
                await asyncio.sleep(_RESUBSCRIBE_S)

    def snapshot_json(self) -> bytes:
        """The board as JSON, rendered once per board version (the hot path of dashboard polls)."""
        version, rendered = self._rendered
        if version != self.board.version:
            rendered = json.dumps(self.board.snapshot(), separators=(",", ":")).encode()
            self._rendered = (self.board.version, rendered)
        return rendered

    @contextlib.asynccontextmanager
    async def events(self) -> AsyncIterator[AsyncIterator[dict[str, Any]]]:
        async with self.local.subscribe(_LOCAL_TOPIC) as events:
            yield events
