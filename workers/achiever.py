"""The plan-achiever worker: drives one stored assembly run with the pure achiever, step by step.

:class:`RunDriver` loads the run, its plan steps and its completed step records from the database and
ticks :class:`app.assembly.achiever.PlanAchiever` with the robot's pose source and gateway. Every completed
step is stored (record and ``last_completed_step``, one transaction) before the next one is sent, so a
crash of this process, or of any other, resumes at the first step not completed. Pause, resume and abort
arrive through the API as a changed ``status`` of the run; the driver reads it every ``poll_s``. Once
stored, what the driver did (started, each step done, completed, failed, paused by the gateway) goes to
dashboards as a ``run_progress`` live event (``app.assembly.progress``); the API tells its own changes.

:func:`run` is the worker of the embedded default: it drives each run (one left ``running`` by a worker
that died first, then the oldest ``pending``) on the simulated KUKA site of the plan's wall design
(``sim.assembly``: controller over RSI, gateway, base camera), one run at a time. It owns its robot: run
one achiever worker per robot. The simulated site is stored with the run at each completed step (blocks,
arm axes, gripper: ``assembly_runs.sim_world``), so a process that takes the run over, or the same one
restarted, resumes it on the same site, placed blocks where they were. The site's gateway lives in this
process and obeys the run's robot's emergency stop from the broker, as the gateway worker
(``workers.gateway.worker``) does for a real one.

With ``INSITU_ACHIEVER_ROBOT_ID`` (:class:`AchieverSettings`; the distributed mode) the worker drives that
robot's runs instead (:func:`drive_robot`): each command goes through :class:`BrokerGateway` to the robot's
gateway process, which drives the arm over RSI (a real KR C4, or ``insitu sim kuka --design``), and is
converted from the poses the pose worker published for the robot's base camera frames (:class:`ResultPoses`),
their ages measured on the robot's clock (the frames' UNIX capture time).
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import tempfile
import time
import uuid
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict
from sqlalchemy import and_, or_, select, update
from sqlalchemy.ext.asyncio import AsyncSession, async_sessionmaker

from app.assembly.achiever import (
    BUILDING_FRAME,
    AchieverConfig,
    Gateway,
    PlanAchiever,
    PoseSource,
    RunStatus,
    StampedPose,
    StepRecord,
)
from app.assembly.block_markers import DesignMarkers, block_poses_of, design_markers
from app.assembly.models import AssemblyRun, AssemblyStepRecord, Plan, WallDesign
from app.assembly.progress import Publish, plan_instructions, publish_stored, publisher
from app.assembly.runs import progress_event, record_row, run_state
from app.core.broker import Broker
from app.core.context import ServiceContext
from app.core.models import utcnow
from app.core.problems import NotFoundError
from app.geometry.transforms import inv
from app.live.topics import robot_topic
from app.robots.estop_latch import stored_latch
from app.robots.gateway_bus import status_topic
from workers.gateway.bus import BrokerGateway, follow_control
from workers.gateway.kuka import KukaRsiGateway

log = logging.getLogger(__name__)


RUN_STALE_AFTER_S = 10.0  # a running run whose driver's heartbeat is older than this is taken over
GATEWAY_WAIT_S = 10.0  # how long the robot's achiever waits to hear its gateway before it says so (and waits on)


@dataclass(frozen=True)
class RunLease:
    """Who drives a claimed run (``driver``: unique per worker) and after how long without a heartbeat another
    worker may take it over. The holder beats four times within that time."""

    driver: str
    stale_after_s: float = RUN_STALE_AFTER_S

    @staticmethod
    def new_driver() -> str:
        return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


class LeaseLostError(RuntimeError):
    """Another worker holds the run now (this one stalled past the lease): stop driving at once."""


class RunDriver:
    """Achieves run ``run_id`` with ``poses`` and ``gateway``; ``now_s`` is the robot's clock; ``publish``
    (None: nobody) gets the run's progress events. With a ``lease`` (a claimed run), it beats the run's
    heartbeat while it drives and stops, sending nothing more, the moment the run has another driver.
    ``site_state`` (a simulated site's ``sim.site_state.site_snapshot``) is stored with the run in the same
    transaction as each completed step; ``explain_stop`` says why the gateway stopped a command
    (``PlanAchiever``'s), for the error of the run it pauses."""

    def __init__(
        self,
        sessionmaker: async_sessionmaker[AsyncSession],
        run_id: int,
        poses: PoseSource,
        gateway: Gateway,
        now_s: Callable[[], float],
        config: AchieverConfig | None = None,
        publish: Publish | None = None,
        lease: RunLease | None = None,
        site_state: Callable[[], dict[str, Any]] | None = None,
        explain_stop: Callable[[int, dict[str, Any]], str] | None = None,
    ) -> None:
        self.sessionmaker = sessionmaker
        self.explain_stop = explain_stop
        self.lease = lease
        self.site_state = site_state
        self.run_id = run_id
        self.poses = poses
        self.gateway = gateway
        self.now_s = now_s
        self.config = config or AchieverConfig()
        self.publish = publish
        self.robot_id: int | None = None
        self._completed: list[StepRecord] = []

    async def load(self) -> PlanAchiever:
        """The achiever for the run as stored now."""
        async with self.sessionmaker() as session:
            run = await session.get(AssemblyRun, self.run_id)
            if run is None:
                raise NotFoundError(f"no run {self.run_id}")
            self.robot_id = run.robot_id
            plan = await plan_instructions(session, run.plan_id)
            records = await session.scalars(
                select(AssemblyStepRecord)
                .where(AssemblyStepRecord.run_id == self.run_id)
                .order_by(AssemblyStepRecord.step_index)
            )
            state = run_state(
                run.status,
                run.last_completed_step,
                run.error,
                [(r.step_index, r.command, r.poses_used) for r in records],
            )
        return PlanAchiever(
            plan,
            state,
            self.poses,
            self.gateway,
            self.now_s,
            self.config,
            lambda _run, r: self._completed.append(r),
            self.explain_stop,
        )

    async def _store_completed(self, session: AsyncSession) -> list[int]:
        """Adds the steps completed since the last store; their indices."""
        done = [record.step_index for record in self._completed]
        for record in self._completed:
            session.add(AssemblyStepRecord(run_id=self.run_id, **record_row(record)))
            await session.execute(
                update(AssemblyRun).where(AssemblyRun.id == self.run_id).values(last_completed_step=record.step_index)
            )
        self._completed.clear()
        if done and self.site_state is not None:
            await session.execute(
                update(AssemblyRun).where(AssemblyRun.id == self.run_id).values(sim_world=self.site_state())
            )
        return done

    async def _tell(self, achiever: PlanAchiever, change: str, last_completed_step: int | None = None) -> None:
        """Publish ``change`` of the run (after ``last_completed_step``: by default the achiever's)."""
        if self.publish is None:
            return
        run = achiever.run
        last = run.last_completed_step if last_completed_step is None else last_completed_step
        await self.publish(
            progress_event(self.run_id, self.robot_id, change, run.status, achiever.steps, last, run.error)
        )

    async def _store_status(self, session: AsyncSession, achiever: PlanAchiever) -> bool:
        """The achiever's own status changes (completed, failed, paused by the gateway); never over an
        abort. Whether it was stored."""
        result = await session.execute(
            update(AssemblyRun)
            .where(AssemblyRun.id == self.run_id, AssemblyRun.status != str(RunStatus.aborted))
            .values(status=str(achiever.run.status), error=achiever.run.error)
        )
        return bool(result.rowcount)

    async def _requested_status(self) -> RunStatus:
        async with self.sessionmaker() as session:
            return RunStatus(await session.scalar(select(AssemblyRun.status).where(AssemblyRun.id == self.run_id)))

    async def _beat(self) -> None:
        """Renew the lease; :class:`LeaseLostError` when the run has another driver."""
        if self.lease is None:
            return
        async with self.sessionmaker() as session:
            result = await session.execute(
                update(AssemblyRun)
                .where(AssemblyRun.id == self.run_id, AssemblyRun.driver == self.lease.driver)
                .values(heartbeat_at=utcnow())
                .execution_options(synchronize_session=False)
            )
            await session.commit()
        if not result.rowcount:
            raise LeaseLostError(f"run {self.run_id} is driven by another worker now")

    @staticmethod
    def _follow(achiever: PlanAchiever, requested: RunStatus) -> None:
        """Apply a status the API set."""
        status = achiever.run.status
        if requested == RunStatus.aborted and not achiever.done:
            achiever.abort()
        elif requested == RunStatus.paused and status == RunStatus.running:
            achiever.pause()
        elif requested == RunStatus.running and status == RunStatus.paused:
            achiever.start()

    async def drive(self, tick_s: float = 0.005, poll_s: float = 0.25) -> RunStatus:
        """Run until the run is over (completed, failed, aborted); returns its final status."""
        achiever = await self.load()
        if achiever.done:
            return achiever.run.status
        if achiever.run.status in (RunStatus.pending, RunStatus.running):
            achiever.start()
            async with self.sessionmaker() as session:  # pending -> running, unless the API paused it since
                await session.execute(
                    update(AssemblyRun)
                    .where(AssemblyRun.id == self.run_id, AssemblyRun.status == str(RunStatus.pending))
                    .values(status=str(RunStatus.running), error=None)
                )
                await session.commit()
            await self._tell(achiever, "started")
        loop = asyncio.get_running_loop()
        next_poll = loop.time() + poll_s
        beat_s = None if self.lease is None else self.lease.stale_after_s / 4
        next_beat = loop.time()
        while not achiever.done:
            if beat_s is not None and loop.time() >= next_beat:
                await self._beat()  # before the tick that may send the next command
                next_beat = loop.time() + beat_s
            before = achiever.run.status
            achiever.tick()
            if self._completed or achiever.run.status != before:
                changed = achiever.run.status != before
                async with self.sessionmaker() as session:
                    done = await self._store_completed(session)
                    changed = changed and await self._store_status(session, achiever)
                    await session.commit()
                for index in done:
                    await self._tell(achiever, "step_done", index)
                if changed:
                    await self._tell(achiever, str(achiever.run.status))
            if loop.time() >= next_poll:
                self._follow(achiever, await self._requested_status())
                next_poll = loop.time() + poll_s
            await asyncio.sleep(tick_s)
        log.info("run %s is %s", self.run_id, achiever.run.status)
        return achiever.run.status


CLAIM_POLL_S = 1.0


async def claim_run(
    sessionmaker: async_sessionmaker[AsyncSession], lease: RunLease, robot_id: int | None = None
) -> tuple[int, Any | None] | None:
    """The next run to drive (of robot ``robot_id`` only, unless None), claimed for ``lease.driver``, and its
    plan's wall design JSON (None when the plan has none): a run left ``running`` by a driver whose heartbeat
    went stale first, else the oldest ``pending`` one, which becomes ``running``. One conditional UPDATE per
    candidate, so of two workers one wins it."""
    stale = utcnow() - timedelta(seconds=lease.stale_after_s)
    abandoned = and_(
        AssemblyRun.status == str(RunStatus.running),
        or_(AssemblyRun.heartbeat_at.is_(None), AssemblyRun.heartbeat_at < stale),
    )
    pending = AssemblyRun.status == str(RunStatus.pending)
    if robot_id is not None:
        abandoned, pending = (
            and_(abandoned, AssemblyRun.robot_id == robot_id),
            and_(pending, AssemblyRun.robot_id == robot_id),
        )
    async with sessionmaker() as session:
        for claimable in (abandoned, pending):
            candidates = await session.scalars(
                select(AssemblyRun.id).where(claimable).order_by(AssemblyRun.id).limit(10)
            )
            for run_id in list(candidates):
                claimed = await session.execute(
                    update(AssemblyRun)
                    .where(AssemblyRun.id == run_id, claimable)
                    .values(status=str(RunStatus.running), driver=lease.driver, heartbeat_at=utcnow())
                    .execution_options(synchronize_session=False)
                )
                await session.commit()
                if claimed.rowcount:
                    return run_id, await _design_of(session, run_id)
    return None


async def _design_of(session: AsyncSession, run_id: int) -> Any | None:
    plan = await session.scalar(
        select(Plan).join(AssemblyRun, AssemblyRun.plan_id == Plan.id).where(AssemblyRun.id == run_id)
    )
    if plan is None or plan.wall_design_id is None:
        return None
    design_row = await session.get(WallDesign, plan.wall_design_id)
    return None if design_row is None else design_row.design


async def obey_emergency_stop(ctx: ServiceContext, robot_id: int, gateway: KukaRsiGateway) -> asyncio.Task[None]:
    """Follow robot ``robot_id``'s control topic and its stored emergency-stop latch (listening, and as the
    latch stands, once this returns). Fail-safe: should the listener die, the gateway is stopped, as no
    emergency stop could reach it any more."""
    subscribed = asyncio.Event()
    latch = stored_latch(ctx.sessionmaker, robot_id)
    task = asyncio.create_task(
        follow_control(ctx.broker, ctx.settings.key_prefix, robot_id, gateway, subscribed, latch)
    )

    def stop_when_gone(done: asyncio.Task[None]) -> None:
        if not done.cancelled():
            log.error("robot %s: the emergency stop channel is gone (%s); stopping", robot_id, done.exception())
            gateway.emergency_stop()

    task.add_done_callback(stop_when_gone)
    listening = asyncio.ensure_future(subscribed.wait())
    await asyncio.wait([listening, task], timeout=10.0, return_when=asyncio.FIRST_COMPLETED)
    listening.cancel()
    return task


async def drive_on_simulated_site(
    ctx: ServiceContext,
    run_id: int,
    design_json: Any,
    config: Any = None,
    on_start: Callable[[Any], None] | None = None,
    lease: RunLease | None = None,
) -> RunStatus:
    """Drive run ``run_id`` on the simulated site of ``design_json`` (``sim.assembly``): the one stored with
    the run when it has completed a step before (in this process or another), else a fresh one. The site's
    gateway obeys the emergency stop of the run's robot (``gateway.<robot_id>.control``) as the gateway
    worker would, and its controller the operator's RSI restart (``controller.<robot_id>.operator``) as a KR C4
    its pendant; ``on_start`` (a test hook) gets the simulation once it runs."""
    from app.robots.arm.rsi import controller_topic
    from sim.assembly import AssemblySimulation, SimulationConfig
    from sim.kuka import obey_restarts
    from sim.site_state import restore_site, site_snapshot

    config = config or SimulationConfig()
    async with ctx.sessionmaker() as session:
        stored = (
            await session.execute(select(AssemblyRun.robot_id, AssemblyRun.sim_world).where(AssemblyRun.id == run_id))
        ).first()
    robot_id, sim_world = stored if stored is not None else (None, None)
    with tempfile.TemporaryDirectory() as tmp:
        simulation = await asyncio.to_thread(AssemblySimulation, design_json, config, Path(tmp) / "run.json")
        if sim_world is not None:
            restore_site(simulation, sim_world)
        await asyncio.to_thread(simulation.start)
        control = restarts = None
        try:
            if robot_id is not None:
                control = await obey_emergency_stop(ctx, robot_id, simulation.gateway)
                topic = controller_topic(ctx.settings.key_prefix, robot_id)
                restarts = asyncio.create_task(obey_restarts(ctx.broker, topic, simulation.controller))
            else:
                log.warning("run %s names no robot: no emergency stop reaches its simulated gateway", run_id)
            if on_start is not None:
                on_start(simulation)
            driver = RunDriver(
                ctx.sessionmaker,
                run_id,
                simulation.poses,
                simulation.gateway,
                simulation.clock.now_s,
                AchieverConfig(max_pose_age_s=config.max_pose_age_s),
                publisher(ctx),
                lease,
                site_state=lambda: site_snapshot(simulation),
            )
            return await driver.drive()
        finally:
            listeners = [task for task in (control, restarts) if task is not None]
            for task in listeners:
                task.cancel()
            await asyncio.gather(*listeners, return_exceptions=True)
            await asyncio.to_thread(simulation.close)


async def _fail(ctx: ServiceContext, run_id: int, error: str) -> None:
    async with ctx.sessionmaker() as session:
        run = await session.get(AssemblyRun, run_id)
        if run is None:
            return
        run.status, run.error = str(RunStatus.failed), error
        await session.commit()
        await publish_stored(ctx, session, [run], "failed")


class ResultPoses:
    """The achiever's pose source from the pose worker's results for one robot (``app.robots.pose_results``,
    as the API sends them down the robot's stream): the building frame from the result's ``building``
    (``T_building_base``, fused over the surveyed markers in view: the first paper's eq. 3), each block frame
    from the two tags of its marker (``app.assembly.block_markers``: the block markers a design's staged
    blocks carry). Each pose is stamped with its frame's ``captured_at_s``,
    the robot's clock; a result older than the pose kept is ignored."""

    def __init__(self) -> None:
        self._markers = DesignMarkers({}, {})
        self._latest: dict[str, StampedPose] = {}

    def use_design(self, design_json: Any) -> None:
        """Look for the block markers of ``design_json``'s staged blocks from now on (poses kept are dropped)."""
        from app.assembly.design import parse_design

        self._markers = design_markers(parse_design(design_json))
        self._latest = {}

    def take(self, message: dict[str, Any]) -> None:
        """Keep the poses of one message of the robot's stream topic (anything but a pose result: nothing)."""
        body = message.get("body")
        if message.get("type") != "result" or message.get("kind") != "pose" or not isinstance(body, dict):
            return
        stamp = float(body["captured_at_s"])
        fresh = block_poses_of(body, self._markers, stamp)
        if "building" in body:
            fresh[BUILDING_FRAME] = StampedPose(
                inv(np.asarray(body["building"]["T_building_base"], dtype=float)), stamp
            )
        for frame, pose in fresh.items():
            kept = self._latest.get(frame)
            if kept is None or kept.stamp_s <= pose.stamp_s:
                self._latest[frame] = pose

    def latest(self, frame: str) -> StampedPose | None:
        return self._latest.get(frame)

    async def follow(self, broker: Broker, prefix: str, robot_id: int) -> None:
        """Take robot ``robot_id``'s results until cancelled."""
        async with broker.subscribe(robot_topic(prefix, robot_id)) as messages:
            async for message in messages:
                self.take(message)


class AchieverSettings(BaseSettings):
    """The achiever worker's settings, from ``INSITU_ACHIEVER_*`` environment variables."""

    model_config = SettingsConfigDict(env_prefix="INSITU_ACHIEVER_", extra="ignore")

    robot_id: int | None = Field(
        None,
        description="Drive this robot's runs through its gateway process (insitu worker gateway) with the pose "
        "worker's results; unset: every run on the simulated site of its design, in this process.",
    )
    max_pose_age_s: float = Field(1.0, description="The oldest pose a step may use, seconds of the robot's clock.")
    pose_timeout_s: float = Field(30.0, description="A step that waited this long for a pose pauses its run, s.")
    run_stale_after_s: float = Field(
        RUN_STALE_AFTER_S,
        description="A running run whose driver has not beaten its heartbeat for this long is taken over (its "
        "worker died), seconds; the driver beats four times within it.",
    )


Drive = Callable[[int, Any], Awaitable[RunStatus]]


async def _serve(ctx: ServiceContext, lease: RunLease, drive: Drive, robot_id: int | None = None) -> None:
    """Claim runs (of robot ``robot_id`` only, unless None) one at a time and ``drive`` each, for ever."""
    while True:
        claimed = await claim_run(ctx.sessionmaker, lease, robot_id)
        if claimed is None:
            await asyncio.sleep(CLAIM_POLL_S)
            continue
        run_id, design_json = claimed
        if design_json is None:
            await _fail(ctx, run_id, "the plan has no wall design: its site and staged blocks are built from one")
            continue
        try:
            await drive(run_id, design_json)
        except LeaseLostError:
            log.warning("run %s was taken over by another achiever worker; left to it", run_id)
        except Exception as exc:  # one broken run must not end the worker
            log.exception("run %s failed", run_id)
            await _fail(ctx, run_id, f"achiever worker: {exc}")


async def drive_robot(ctx: ServiceContext, settings: AchieverSettings) -> None:
    """The achiever worker for robot ``settings.robot_id`` (distributed mode): its runs, one at a time, driven
    through its gateway process (:class:`BrokerGateway`) with the pose worker's results (:class:`ResultPoses`),
    on the robot's clock (UNIX time, as its frames are stamped). It claims nothing before it has heard the
    gateway; the gateway obeys the emergency stop itself, and a command it refuses (an emergency stop active)
    pauses the run saying what the gateway said."""
    robot_id = settings.robot_id
    assert robot_id is not None
    lease = RunLease(RunLease.new_driver(), settings.run_stale_after_s)
    prefix = ctx.settings.key_prefix
    poses = ResultPoses()
    following = asyncio.create_task(poses.follow(ctx.broker, prefix, robot_id))
    config = AchieverConfig(max_pose_age_s=settings.max_pose_age_s, pose_timeout_s=settings.pose_timeout_s)
    try:
        async with BrokerGateway(ctx.broker, prefix, robot_id) as gateway:
            while True:
                try:
                    await gateway.wait_for_gateway(GATEWAY_WAIT_S)
                    break
                except TimeoutError:
                    log.warning("robot %s: no gateway heard on %s yet", robot_id, status_topic(prefix, robot_id))
            log.info("achiever for robot %s: its gateway answers", robot_id)

            async def drive(run_id: int, design_json: Any) -> RunStatus:
                poses.use_design(design_json)
                driver = RunDriver(
                    ctx.sessionmaker,
                    run_id,
                    poses,
                    gateway,
                    time.time,
                    config,
                    publisher(ctx),
                    lease,
                    explain_stop=lambda command_id, _command: gateway.errors.get(command_id, ""),
                )
                return await driver.drive()

            serving = asyncio.create_task(_serve(ctx, lease, drive, robot_id))
            try:  # without its results (the broker gone) the worker ends: no run is driven blind
                await asyncio.wait([serving, following], return_when=asyncio.FIRST_COMPLETED)
            finally:
                serving.cancel()
                await asyncio.gather(serving, return_exceptions=True)
            if following.done():
                following.result()  # what the broker said
                raise ConnectionError(f"robot {robot_id}: its pose results stopped arriving")
            serving.result()
    finally:
        following.cancel()
        await asyncio.gather(following, return_exceptions=True)


async def run(ctx: ServiceContext) -> None:
    """The achiever worker: with ``INSITU_ACHIEVER_ROBOT_ID``, :func:`drive_robot`; otherwise, as in the embedded
    default, each run on the simulated site of its design (see the module docstring)."""
    settings = AchieverSettings()
    if settings.robot_id is not None:
        await drive_robot(ctx, settings)
        return
    lease = RunLease(RunLease.new_driver(), settings.run_stale_after_s)
    await _serve(ctx, lease, lambda run_id, design_json: drive_on_simulated_site(ctx, run_id, design_json, lease=lease))
