"""What the frame workers (pose, detect) share: the executor their model runs in, started and warmed up before
the first frame, and the loop that takes frames (a dead worker's first), handles each, and acknowledges it
once its result is stored and announced (or it is rejected).

A frame redelivered after its worker died (or failed to publish) whose result is stored already is announced
from the stored result, not computed again: a result is announced at least once, never lost between the
commit and the publish. Deliveries are counted when a frame is claimed again, so a frame whose handling
kills its worker (or its estimator process) counts as surely as one whose handling raises; the database or
the broker being away does not count. A frame delivered ``frame_max_attempts`` times without finishing is a
dead letter: kept in ``dead_letters`` with its last error (kept on the frame bus, so the worker that gives it
up names the error another worker saw), answered to the robot as a ``frame-failed`` error, and acknowledged,
so it is never tried again and holds up nothing. An estimator process that died is replaced, so the frames
behind the one that killed it go on.

While a worker holds frames it renews their claims every third of ``frame_redeliver_after_s``: an estimate
that takes longer than that is neither handled by a second worker nor counted as a failed delivery; only a
dead worker's frames (or one whose handling raised) are reclaimed.

The executor is ``processes`` spawned processes, niced: where they share cores with the API (the embedded
mode), the API's event loop (acks, results, dashboards) gets a core first and the models take the rest; with
``processes`` 0 it is one thread. A worker keeps two frames in flight per process, so the model is not idle
while a result is stored and sent.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing
import os
import time
from collections.abc import Awaitable, Callable
from concurrent.futures import BrokenExecutor, Executor, ProcessPoolExecutor, ThreadPoolExecutor
from datetime import UTC, datetime
from typing import Any

from prometheus_client import Counter, Gauge, Histogram
from sqlalchemy import select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import IntegrityError
from sqlalchemy.ext.asyncio import AsyncSession

from app.core.broker import raise_if_cancelled
from app.core.context import ServiceContext
from app.core.errors import unavailable_service
from app.core.transport import QueuedFrame
from app.live.topics import publish_live, robot_topic
from app.robots.models import DeadLetter, FrameResult
from app.streaming import protocol

log = logging.getLogger(__name__)

FRAMES_PROCESSED = Counter("insitu_frames_processed_total", "Frames a worker finished", ["stream", "outcome"])
FRAME_LATENCY = Histogram(
    "insitu_frame_result_seconds",
    "From a frame's arrival at the API to its stored result",
    ["stream"],
    buckets=(0.01, 0.025, 0.05, 0.1, 0.15, 0.25, 0.5, 1.0, 2.5, 10.0),
)
FRAME_WORKER_READY = Gauge(
    "insitu_frame_worker_ready", "Frame workers of this process whose model processes have started", ["stream"]
)
ESTIMATOR_NICE = 5
MAX_ERROR_CHARS = 2000  # dead_letters.error
DIED = "its worker stopped while handling it (killed, or its process crashed)"


def estimator_pool(processes: int, name: str) -> Executor:
    """``processes`` spawned, niced processes, or one thread named ``name`` when that is 0."""
    if processes <= 0:
        return ThreadPoolExecutor(1, thread_name_prefix=name)
    context = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(processes, mp_context=context, initializer=os.nice, initargs=(ESTIMATOR_NICE,))


def insert_for(session: AsyncSession) -> Callable[..., Any]:
    """The dialect's INSERT (with ON CONFLICT DO NOTHING) for the session's database."""
    return (postgresql if session.bind.dialect.name == "postgresql" else sqlite).insert


async def insert_frame_result(
    session: AsyncSession, frame: QueuedFrame, body: dict[str, Any], frame_path: str | None = None
) -> bool:
    """Insert the frame's ``FrameResult`` of its stream unless it is already there (a redelivered frame);
    whether it was new. Not committed."""
    statement = (
        insert_for(session)(FrameResult)
        .values(
            robot_id=frame.robot_id,
            frame_seq=frame.seq,
            kind=frame.stream,
            captured_at=datetime.fromtimestamp(float(frame.meta["captured_at_s"]), UTC),
            body=body,
            frame_path=frame_path,
        )
        .on_conflict_do_nothing(index_elements=["robot_id", "frame_seq", "kind"])
    )
    return (await session.execute(statement)).rowcount == 1


class FrameWorker:
    """Takes the frames of ``stream`` and hands each to :meth:`handle`; subclasses say what is done with one.
    ``warm_up`` (picklable) is run in the executor ``in_flight`` times before the first frame is taken."""

    stream: str

    def __init__(self, ctx: ServiceContext, consumer: str, processes: int, warm_up: Callable[[], object]) -> None:
        self.ctx = ctx
        self.consumer = consumer
        # Two frames per process: one in the model while the other's result is stored and sent.
        self.in_flight = 2 * max(1, processes)
        self.processes = processes
        self.pool = estimator_pool(processes, self.stream)
        self.warm_up = warm_up
        self.held: dict[str, QueuedFrame] = {}  # the frames taken here and not finished, by delivery

    async def handle(self, frame: QueuedFrame) -> None:
        raise NotImplementedError

    def event(self, frame: QueuedFrame, body: dict[str, Any]) -> dict[str, Any]:
        """The dashboards' live event of the frame's result ``body``."""
        raise NotImplementedError

    async def done(self, frame: QueuedFrame, outcome: str) -> None:
        """Acknowledge the frame, counted by ``outcome`` (stored, duplicate, announced, rejected, stale,
        dead-letter)."""
        await self.ctx.frame_bus.ack(frame)
        FRAMES_PROCESSED.labels(self.stream, outcome).inc()

    async def tell_robot(self, frame: QueuedFrame, code: str, detail: str) -> None:
        """An ``error`` about this frame (its ``seq`` and this stream's ``kind``) down the robot's stream."""
        error = protocol.ProtocolError(code, detail, frame.seq).to_message() | {"kind": self.stream}
        await self.ctx.broker.publish(robot_topic(self.ctx.settings.key_prefix, frame.robot_id), error)

    async def reject_image(self, frame: QueuedFrame, detail: str) -> None:
        """An image that fails when decoded: a ``corrupt-image`` error to the robot, and the frame is done."""
        await self.tell_robot(frame, "corrupt-image", detail)
        await self.done(frame, "rejected")

    async def announce(self, frame: QueuedFrame, body: dict[str, Any]) -> None:
        """Send the frame's stored result to the robot (a ``result`` of this stream's kind) and the dashboards."""
        prefix = self.ctx.settings.key_prefix
        await self.ctx.broker.publish(
            robot_topic(prefix, frame.robot_id), protocol.result(frame.seq, self.stream, body)
        )
        await publish_live(self.ctx.broker, prefix, self.event(frame, body))

    async def store_and_publish(
        self, frame: QueuedFrame, store: Callable[[AsyncSession], Awaitable[bool]], body: dict[str, Any]
    ) -> None:
        """Store once (``store`` says whether what it stored was new; this commits it), announce what is new,
        then acknowledge. A store the database refuses (its robot or mission was deleted meanwhile: nothing to
        store it for) rejects the frame."""
        try:
            async with self.ctx.sessionmaker() as session:
                stored = await store(session)
                await session.commit()
        except IntegrityError:
            await self.done(frame, "rejected")
            return
        if stored:
            await self.announce(frame, body)
            FRAME_LATENCY.labels(self.stream).observe(max(0.0, time.time() - float(frame.meta["received_at_s"])))
        await self.done(frame, "stored" if stored else "duplicate")

    async def stored_body(self, frame: QueuedFrame) -> dict[str, Any] | None:
        """The frame's stored result body of this stream, if a worker stored it already."""
        async with self.ctx.sessionmaker() as session:
            return await session.scalar(
                select(FrameResult.body).where(
                    FrameResult.robot_id == frame.robot_id,
                    FrameResult.frame_seq == frame.seq,
                    FrameResult.kind == self.stream,
                )
            )

    async def redelivered(self, frame: QueuedFrame) -> None:
        """A frame another worker held: announced from its stored result when there is one (that worker died or
        failed to publish after the commit), else handled afresh."""
        body = await self.stored_body(frame)
        if body is None:
            await self.handle(frame)
            return
        await self.announce(frame, body)
        await self.done(frame, "announced")

    async def attempt(self, frame: QueuedFrame, redelivered: bool) -> None:
        """Handle the frame once; one that fails stays held for redelivery, where its delivery is counted
        (``claim_again``). A failure because the database or the broker is away is excused and raised."""
        pool = self.pool
        try:
            await (self.redelivered(frame) if redelivered else self.handle(frame))
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            if isinstance(exc, BrokenExecutor) and self.pool is pool:  # its estimator process died
                self.pool = estimator_pool(self.processes, self.stream)
                pool.shutdown(wait=False, cancel_futures=True)
            if unavailable_service(exc) is not None:
                with contextlib.suppress(Exception):  # the broker away too: then it counts
                    await self.ctx.frame_bus.excuse(frame)
                raise
            log.warning(
                "%s worker %s: frame %s of robot %s failed; it will be delivered again",
                *(self.stream, self.consumer, frame.seq, frame.robot_id),
                exc_info=True,
            )
            await self.ctx.frame_bus.note_error(frame, f"{type(exc).__name__}: {exc}"[:MAX_ERROR_CHARS])

    async def claim_again(self, frame: QueuedFrame) -> None:
        """A reclaimed frame: its delivery that did not finish is counted; the ``frame_max_attempts``-th makes
        it a dead letter (with the last error its handling raised, in any worker, or that its worker died), else
        it is handled again."""
        unfinished = await self.ctx.frame_bus.fail(frame)
        attempts = self.ctx.settings.frame_max_attempts
        if unfinished < attempts:
            log.info(
                "%s worker %s: frame %s of robot %s again (%d of %d attempts failed)",
                self.stream,
                self.consumer,
                frame.seq,
                frame.robot_id,
                unfinished,
                attempts,
            )
            await self.attempt(frame, redelivered=True)
            return
        await self.dead_letter(frame, await self.ctx.frame_bus.last_error(frame) or DIED, unfinished)

    async def dead_letter(self, frame: QueuedFrame, error: str, attempts: int) -> None:
        """Keep the frame in ``dead_letters``, tell the robot (``frame-failed``), and acknowledge it."""
        try:
            async with self.ctx.sessionmaker() as session:
                session.add(
                    DeadLetter(
                        robot_id=frame.robot_id,
                        stream=self.stream,
                        frame_seq=frame.seq,
                        attempts=attempts,
                        error=error,
                        meta=frame.meta,
                    )
                )
                await session.commit()
        except IntegrityError:  # the robot was deleted meanwhile: nobody to keep it for
            pass
        await self.tell_robot(frame, "frame-failed", f"given up after {attempts} attempts: {error}")
        await self.done(frame, "dead-letter")

    async def next_frames(self, reclaim_due: float) -> tuple[list[QueuedFrame], bool, float]:
        """Frames of dead (or failed) workers first, checked every half redelivery period, then new ones; and
        whether they are redelivered."""
        idle_s = self.ctx.settings.frame_redeliver_after_s
        if time.monotonic() >= reclaim_due:
            reclaimed = await self.ctx.frame_bus.reclaim(self.stream, self.consumer, idle_s)
            reclaim_due = time.monotonic() + idle_s / 2
            if reclaimed:
                log.info("%s worker %s reclaimed %d frames", self.stream, self.consumer, len(reclaimed))
                return reclaimed, True, reclaim_due
        return await self.ctx.frame_bus.take(self.stream, self.consumer, block_s=1.0), False, reclaim_due

    async def _work(self) -> None:
        reclaim_due = 0.0
        while True:
            try:
                frames, redelivered, reclaim_due = await self.next_frames(reclaim_due)
                raise_if_cancelled()  # before any of them is handled: they are redelivered
                self.held |= {frame.delivery: frame for frame in frames}
                try:
                    for frame in frames:
                        await (self.claim_again(frame) if redelivered else self.attempt(frame, redelivered=False))
                        self.release(frame)  # finished, or failed: then it is for a reclaim
                finally:
                    for frame in frames:
                        self.release(frame)
            except asyncio.CancelledError:
                raise
            except Exception:  # database or broker away: the frames stay unacknowledged; try again soon
                log.warning("%s worker %s: frame not finished", self.stream, self.consumer, exc_info=True)
                await asyncio.sleep(1.0)

    def release(self, frame: QueuedFrame) -> None:
        """Stop renewing the frame's claim (unless another loop here took it again since)."""
        if self.held.get(frame.delivery) is frame:
            del self.held[frame.delivery]

    async def keep_claims(self) -> None:
        """Renew the claims of the frames held here every third of the redelivery period, until cancelled."""
        while True:
            await asyncio.sleep(self.ctx.settings.frame_redeliver_after_s / 3)
            if not self.held:
                continue
            try:
                await self.ctx.frame_bus.keep(self.consumer, list(self.held.values()))
                raise_if_cancelled()
            except Exception:  # the broker away: the claims run out, and the frames are redelivered
                log.warning("%s worker %s: claims not renewed", self.stream, self.consumer, exc_info=True)

    async def run(self) -> None:
        """Start the executor (warmed up), then ``in_flight`` take-and-handle loops and the loop that keeps
        their frames' claims, until cancelled."""
        try:
            loop = asyncio.get_running_loop()
            try:
                await asyncio.gather(*(loop.run_in_executor(self.pool, self.warm_up) for _ in range(self.in_flight)))
            except Exception:  # in the embedded mode nothing else would say why this stream's frames wait
                log.exception("%s worker %s: its model did not start", self.stream, self.consumer)
                raise
            FRAME_WORKER_READY.labels(self.stream).inc()
            try:
                await asyncio.gather(self.keep_claims(), *(self._work() for _ in range(self.in_flight)))
            finally:
                FRAME_WORKER_READY.labels(self.stream).dec()
        finally:
            self.pool.shutdown(wait=False, cancel_futures=True)
