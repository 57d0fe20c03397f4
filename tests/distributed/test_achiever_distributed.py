"""The distributed achiever on the real PostgreSQL and Redis: runs of the curved wall's first blocks, created
through the API, claimed by ``insitu worker achiever`` (``INSITU_ACHIEVER_ROBOT_ID``) and driven through
``insitu worker gateway`` over Redis, which drives the simulated KUKA process (``insitu sim kuka --design``)
over RSI; that site's base camera streams to the API like a robot's, and every command is converted from the
poses ``insitu worker pose`` published (block markers, building frame). The blocks stand where the design
says, as the embedded default builds them; the run is completed in the database, every step stored once.

The same deployment (:func:`deployment`) takes an emergency stop pressed through the API while the arm moves
(the arm, as its controller reports it over RSI, halts; the run pauses; the latch is stored; only a
supervisor's release lets a resumed run finish), and an achiever worker SIGKILLed in the middle of a move and
started again (it takes the same run over on the same site, the placed block where it stood), and the simulated
site itself SIGKILLed and started again with its ``--state`` (it resumes as it stood, the placed block there)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from app.assembly.design import parse_design
from app.assembly.layout import lay_out
from app.assembly.plan_format import Instruction, emit
from app.assembly.sequence import generate_plan
from app.auth.service import create_token
from app.core.broker import create_broker
from app.core.settings import Settings
from app.robots.gateway_bus import status_topic
from sim.assembly import first_blocks_steps
from sim.base_camera import register_kuka
from sim.scene import site_for_design
from tests.streaming.stack import mode_settings, serve, service_context

pytestmark = pytest.mark.services
ROOT = Path(__file__).resolve().parents[2]
DESIGN_PATH = ROOT / "examples" / "curved-wall.json"
DESIGN = json.loads(DESIGN_PATH.read_text())
TIME_SCALE = 8.0  # simulated seconds per wall second at the simulated site
SLOW_TIME_SCALE = 2.0  # the site-kill test's: the 0.3 m retreat takes 0.8 s, time to see the release kept first
RUN_WAIT_S = 180.0  # wall seconds a run may take to reach what a test waits for (a loaded host runs it slowly)
RUN_STALE_AFTER_S = 2.0  # the achiever's lease: a restarted worker takes its run over this soon
STEPS_PER_BLOCK = 9  # open, approach, down, close, up, over the wall, down, open, retreat
CARRY_STEP, RELEASE_STEP = 4, 7  # the index of the lift before the carry to the wall; of the release there
STILL_M = 0.0005  # a tool that stays within this of where it stopped stands still
# The stop reaches the gateway through the API, PostgreSQL and Redis; the arm held then goes on to the pose its
# controller was commanded before (at most sim.kuka.ControllerConfig.max_lead_m, 50 mm, ahead of the tool) and
# brakes there. Measured: held 0.09 s after the press, still 0.05 s later, 5.5 mm on (load 6); at load 13-20,
# where the axes lag their command, held 0.08-0.23 s after, still 0.3 s later, 27-48 mm on.
HEARD_WITHIN_S = 1.0  # wall seconds from the stop pressed to the gateway holding the arm
HALT_WITHIN_S = 1.0  # wall seconds from the gateway holding the arm to the arm still
HALT_WITHIN_M = 0.06  # how far the tool may go on meanwhile


@pytest.fixture
def distributed(tmp_path: Path, migrated_template: Path):
    with mode_settings("distributed", tmp_path, migrated_template, pose_processes=0) as settings:
        yield settings


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _end(process: subprocess.Popen[bytes], sig: signal.Signals) -> None:
    """Send ``sig`` to ``process``; then, after a while, SIGKILL whatever is left of it and its children."""
    if process.poll() is None:
        process.send_signal(sig)
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(15)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(process.pid, signal.SIGKILL)
    process.wait(5)


@dataclass(frozen=True)
class ToolSample:
    """One gateway state message as heard: the gateway's UNIX time, the tool pose the controller reported
    over RSI (robot base frame), whether the gateway holds an emergency stop, and the status of each of its
    commands in the order they were sent (the deployment's first run sends one a step: ``commands[i]`` is
    step ``i``'s)."""

    stamp_s: float
    T_base_tcp: np.ndarray
    estopped: bool
    commands: tuple[str, ...]


@dataclass
class Deployment:
    """A distributed deployment around the simulated site of the curved wall: the API on a loopback port and,
    each a process of its own on the scratch PostgreSQL and Redis, the robot's gateway, the pose worker, the
    achiever worker of the robot and the simulated site (``insitu sim kuka --design``, its report of the
    wall in ``report``, itself in ``state``, its RSI sent to ``rsi_port``). ``samples``: every state message of the
    robot's gateway since it started, each waking whoever awaits ``heard``."""

    settings: Settings
    tmp_path: Path
    url: str
    robot_id: int
    robot_token: str
    supervisor: dict[str, str]
    viewer: dict[str, str]
    report: Path
    state: Path
    rsi_port: int
    processes: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    samples: list[ToolSample] = field(default_factory=list)
    heard: asyncio.Event = field(default_factory=asyncio.Event)
    time_scale: float = TIME_SCALE

    def start(self, name: str, args: list[str], **env: str) -> None:
        """``insitu ARGS`` as process ``name`` (a session of its own, so it ends with its children), its
        output in ``<name>.log`` (appended: a restarted process keeps what the one before said)."""
        environment = {
            **os.environ,
            "INSITU_DATABASE_URL": self.settings.database_url,
            "INSITU_BROKER_URL": self.settings.broker_url,
            "INSITU_KEY_PREFIX": self.settings.key_prefix,
            "INSITU_POSE_PROCESSES": str(self.settings.pose_processes),
            "INSITU_DATA_DIR": str(self.settings.data_dir),
            "INSITU_LOG_LEVEL": "WARNING",
            **env,
        }
        with (self.tmp_path / f"{name}.log").open("ab") as out:
            self.processes[name] = subprocess.Popen(
                [sys.executable, "-m", "app.cli", *args],
                cwd=ROOT,
                env=environment,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )

    def start_achiever(self) -> None:
        env = {
            "INSITU_ACHIEVER_ROBOT_ID": str(self.robot_id),
            "INSITU_ACHIEVER_MAX_POSE_AGE_S": "2.0",
            "INSITU_ACHIEVER_RUN_STALE_AFTER_S": str(RUN_STALE_AFTER_S),
        }
        self.start("achiever", ["worker", "achiever"], **env)

    def start_site(self) -> None:
        site = ["sim", "kuka", "--rsi-port", str(self.rsi_port), "--time-scale", str(self.time_scale)]
        site += ["--design", str(DESIGN_PATH), "--stream-to", self.url, "--robot-id", str(self.robot_id)]
        site += ["--robot-token", self.robot_token, "--report", str(self.report), "--state", str(self.state)]
        self.start("site", site)

    def kill(self, name: str) -> None:
        """SIGKILL process ``name`` and its children, as a crash would end them."""
        os.killpg(self.processes[name].pid, signal.SIGKILL)
        self.processes[name].wait(5)

    def stop_all(self) -> None:
        """End the processes still running (the simulated site on SIGINT, so it closes its camera process)."""
        for name, process in reversed(self.processes.items()):
            if process.poll() is None:
                process.send_signal(signal.SIGINT if name == "site" else signal.SIGTERM)
        for process in self.processes.values():
            _end(process, signal.SIGTERM)

    def all_running(self) -> bool:
        return all(process.poll() is None for process in self.processes.values())

    def logs(self) -> dict[str, str]:
        return {log.stem: log.read_text()[-3000:] for log in self.tmp_path.glob("*.log")}

    def blocks(self) -> list[dict[str, Any]]:
        """The site's report of its blocks against the design (``sim.kuka_site.KukaSite.report``)."""
        return json.loads(self.report.read_text())["blocks"]

    def api(self, headers: dict[str, str] | None = None) -> httpx.AsyncClient:
        return httpx.AsyncClient(base_url=self.url, headers=headers or self.supervisor, timeout=30.0)

    async def post_run(self, api: httpx.AsyncClient, blocks: int) -> tuple[int, list[Instruction]]:
        """A run of the wall's first ``blocks`` blocks for the robot, posted by the supervisor; its id, steps."""
        design = parse_design(DESIGN)
        plan = generate_plan(design, lay_out(design))
        steps = first_blocks_steps(plan, blocks)
        design_id = (await api.post("/api/v1/designs", json=DESIGN)).json()["id"]
        body = {"name": f"first {blocks} blocks", "text": emit(type(plan)(tuple(steps))), "wall_design_id": design_id}
        plan_id = (await api.post("/api/v1/plans", json=body)).json()["id"]
        created = await api.post("/api/v1/runs", json={"plan_id": plan_id, "robot_id": self.robot_id})
        assert created.status_code == 201, created.text
        return created.json()["id"], steps

    async def wait_until(self, api: httpx.AsyncClient, run_id: int, wall_s: float, reached: Any) -> dict[str, Any]:
        """Poll the run every 50 ms until ``reached(state)``; fail after ``wall_s`` or when a process ended."""
        deadline = time.monotonic() + wall_s
        while not reached(state := (await api.get(f"/api/v1/runs/{run_id}")).json()):
            assert time.monotonic() < deadline, f"not within {wall_s} s: {state}"
            assert self.all_running(), ("a process of the deployment ended", self.logs())
            await asyncio.sleep(0.05)
        return state

    async def until_over(self, api: httpx.AsyncClient, run_id: int, wall_s: float) -> dict[str, Any]:
        return await self.wait_until(api, run_id, wall_s, lambda s: s["status"] not in ("pending", "running"))

    async def follow_gateway(self) -> None:
        """Keep every state message of the robot's gateway in ``samples`` until cancelled."""
        broker = create_broker(self.settings.broker_url)
        try:
            async with broker.subscribe(status_topic(self.settings.key_prefix, self.robot_id)) as states:
                async for state in states:
                    if state.get("T_base_tcp") is not None:
                        pose = np.asarray(state["T_base_tcp"], dtype=float)
                        estopped, commands = bool(state["estopped"]), tuple(state["commands"].values())
                        self.samples.append(ToolSample(float(state["stamp_s"]), pose, estopped, commands))
                        self.heard.set()
        finally:
            await broker.close()

    async def until_moving(self, step: int, distance_m: float, wall_s: float) -> None:
        """Wait until the gateway's state messages show step ``step``'s move under way, the tool ``distance_m``
        on (:func:`_under_way`), each message looked at as it comes; fail after ``wall_s``, when a process
        ended, or when the move ended first."""
        deadline = time.monotonic() + wall_s
        while True:
            self.heard.clear()
            if _under_way(self.samples, step, distance_m):
                return
            assert time.monotonic() < deadline, f"step {step} not under way within {wall_s} s: {self.samples[-1:]}"
            assert self.all_running(), ("a process of the deployment ended", self.logs())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.heard.wait(), 0.5)

    async def next_sample(self, wall_s: float = 10.0) -> ToolSample:
        """The gateway's first state message stamped from now on."""
        now_s, deadline = time.time(), time.monotonic() + wall_s
        while not self.samples or self.samples[-1].stamp_s < now_s:
            assert time.monotonic() < deadline, "the gateway's state did not come"
            self.heard.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.heard.wait(), 0.5)
        return self.samples[-1]

    def tool_speed_m_s(self) -> float:
        """The tool's speed between the last two state messages, metres per wall second."""
        if len(self.samples) < 2:
            return 0.0
        a, b = self.samples[-2:]
        return float(np.linalg.norm(b.T_base_tcp[:3, 3] - a.T_base_tcp[:3, 3])) / max(b.stamp_s - a.stamp_s, 1e-3)


async def _seed(settings: Settings) -> tuple[int, str, str, str]:
    """The simulated site's building marker surveyed, its KUKA and robot token, a supervisor's and a viewer's
    token."""
    async with service_context(settings) as ctx:
        robot_id, robot_token = await register_kuka(ctx.sessionmaker, site_for_design(parse_design(DESIGN)))
        async with ctx.sessionmaker() as session:
            supervisor, _ = await create_token(session, "supervisor")
            viewer, _ = await create_token(session, "viewer")
            await session.commit()
        return robot_id, robot_token, supervisor, viewer


@pytest.fixture
def time_scale() -> float:
    """The simulated site's simulated seconds per wall second (a test parametrizes it to slow the arm down)."""
    return TIME_SCALE


@pytest.fixture
async def deployment(distributed: Settings, tmp_path: Path, time_scale: float) -> AsyncIterator[Deployment]:
    """The deployment of the module docstring, started (the site waits for its gateway, the achiever for its
    gateway too); its gateway's state followed from the start."""
    settings = distributed
    robot_id, robot_token, supervisor, viewer = await _seed(settings)
    rsi_port = _free_udp_port()
    with serve(settings, workers=False) as server:
        running = Deployment(
            settings,
            tmp_path,
            server.url,
            robot_id,
            robot_token,
            {"Authorization": f"Bearer {supervisor}"},
            {"Authorization": f"Bearer {viewer}"},
            tmp_path / "site.json",
            tmp_path / "site-state.json",
            rsi_port,
            time_scale=time_scale,
        )
        following = asyncio.create_task(running.follow_gateway())
        try:
            gateway_env = {"INSITU_GATEWAY_ROBOT_ID": str(robot_id), "INSITU_GATEWAY_RSI_PORT": str(rsi_port)}
            running.start("gateway", ["worker", "gateway"], **gateway_env)
            running.start("pose", ["worker", "pose"])
            running.start_achiever()
            running.start_site()
            yield running
        finally:
            following.cancel()
            await asyncio.gather(following, return_exceptions=True)
            running.stop_all()  # while the API still answers the site's camera


def _assert_built(deployment: Deployment, state: dict[str, Any], stored: list[dict], steps: list) -> list[dict]:
    """The run completed with each step stored once, and its blocks placed, within 3 mm and 1 degree of the
    design, in the site's truth; the placed blocks."""
    assert state["status"] == "completed" and state["last_completed_step"] == len(steps) - 1, (state, deployment.logs())
    assert [s["step_index"] for s in stored] == list(range(len(steps)))
    blocks = deployment.blocks()
    placed = [b for b in blocks if b["placed"]]
    assert [b["staged_block"] for b in placed] == [b["staged_block"] for b in blocks[: len(steps) // STEPS_PER_BLOCK]]
    assert all(b["position_error_mm"] <= 3.0 and b["yaw_error_deg"] <= 1.0 for b in placed), placed
    return placed


async def test_a_distributed_achiever_builds_the_first_blocks_through_the_gateway_process(deployment):
    async with deployment.api() as api:
        run_id, steps = await deployment.post_run(api, blocks=2)
        state = await deployment.until_over(api, run_id, RUN_WAIT_S)
        stored = (await api.get(f"/api/v1/runs/{run_id}/steps")).json()
    await asyncio.sleep(0.5)  # the site's report of the wall as the last step left it
    _assert_built(deployment, state, stored, steps)
    used = [(frame, pose["age_s"]) for s in stored for frame, pose in s["poses_used"].items()]
    assert sorted({frame for frame, _ in used}) == ["block100", "block101", "building"]  # as the site stages them
    assert all(0.0 <= age_s <= 2.0 for _, age_s in used)  # seconds of the robot's clock since the frame was taken


def _under_way(samples: list[ToolSample], step: int, distance_m: float) -> bool:
    """Whether the gateway's state messages show step ``step``'s move running still, the tool ``distance_m``
    on from where the first message of it running had it (the arm well into that move, whatever the host's
    pace). Told by the gateway as it drives the arm, not by the run as stored: a poll of the run can miss
    the whole of a short move (the retreat takes 0.2 s), and then the condition would never hold. A move
    that ended before it was seen under way skips the test: the host was too slow to catch it, which says
    nothing of the product."""
    moving = [s for s in samples if len(s.commands) > step and s.commands[step] == "running"]
    if not moving or len(samples[-1].commands) <= step:
        return False
    if samples[-1].commands[step] != "running":
        pytest.skip(f"step {step}'s move ended ({samples[-1].commands[step]}) before this host saw it under way")
    return float(np.linalg.norm(moving[-1].T_base_tcp[:3, 3] - moving[0].T_base_tcp[:3, 3])) >= distance_m


def _halt(samples: list[ToolSample], pressed_at_s: float, still_for_s: float) -> tuple[float, float, float] | None:
    """After the stop pressed at ``pressed_at_s`` (UNIX time): how long it took to reach the gateway (its
    first state message holding the stop), how long the tool then took to stand still (from then on no state
    message more than :data:`STILL_M` from it for ``still_for_s``), wall seconds, and how far it went
    meanwhile, metres; None until the messages show it."""
    held = [s for s in samples if s.stamp_s >= pressed_at_s and s.estopped]
    for i, halted in enumerate(held):
        rest = held[i:]
        if rest[-1].stamp_s - halted.stamp_s < still_for_s:
            return None
        p = halted.T_base_tcp[:3, 3]
        if all(np.linalg.norm(s.T_base_tcp[:3, 3] - p) < STILL_M for s in rest):
            travel_m = float(np.linalg.norm(p - held[0].T_base_tcp[:3, 3]))
            return held[0].stamp_s - pressed_at_s, halted.stamp_s - held[0].stamp_s, travel_m
    return None


async def test_an_emergency_stop_through_the_api_halts_the_arm_and_pauses_the_run_until_released(deployment):
    robot = f"/api/v1/robots/{deployment.robot_id}/estop"
    async with deployment.api() as api:
        run_id, steps = await deployment.post_run(api, blocks=1)
        # Block100 in the gripper, on its way to the wall (step 6, the carry).
        await deployment.until_moving(CARRY_STEP + 1, 0.3, RUN_WAIT_S)
        speed_m_s = deployment.tool_speed_m_s()
        pressed_at_s = time.time()
        stop = await api.post(robot)
        assert stop.status_code == 200 and stop.json()["paused_runs"] == [run_id], stop.text
        deadline = time.monotonic() + 10.0
        while (halt := _halt(deployment.samples, pressed_at_s, still_for_s=1.0)) is None:
            assert time.monotonic() < deadline, "the arm did not stand still"
            await asyncio.sleep(0.05)
        heard_after_s, halted_after_s, travel_m = halt
        print(
            f"tool at {speed_m_s:.2f} m/s: the gateway held {heard_after_s:.3f} s after the stop was pressed, "
            f"the tool still {halted_after_s:.3f} s later, {travel_m * 1000:.1f} mm on"
        )
        assert heard_after_s < HEARD_WITHIN_S, halt
        assert halted_after_s < HALT_WITHIN_S and travel_m < HALT_WITHIN_M, (halt, speed_m_s)
        state = (await api.get(f"/api/v1/runs/{run_id}")).json()
        assert state["status"] == "paused" and state["last_completed_step"] == CARRY_STEP, state
        latch = (await api.get(robot)).json()
        assert latch["estopped"] and latch["events"][0]["action"] == "estop"
        assert latch["events"][0]["role"] == "supervisor"

        # Resumed while the stop holds, the run sends the step again; the gateway refuses it: paused again.
        assert (await api.post(f"/api/v1/runs/{run_id}/resume")).status_code == 200
        refused = await deployment.wait_until(
            api, run_id, 30.0, lambda s: s["status"] == "paused" and "emergency stop is active" in (s["error"] or "")
        )
        assert refused["last_completed_step"] == CARRY_STEP
        for token in (deployment.viewer, {"Authorization": f"Bearer {deployment.robot_token}"}):
            async with deployment.api(token) as other:
                assert (await other.post(f"{robot}/release")).status_code == 403
        assert (await api.get(robot)).json()["estopped"]
        released = await api.post(f"{robot}/release")
        assert released.status_code == 200 and released.json()["action"] == "release", released.text
        deadline = time.monotonic() + 30.0  # a loaded host: the release crosses the API, Redis and the gateway
        while deployment.samples[-1].estopped:
            assert time.monotonic() < deadline, ("the gateway did not hear the release", deployment.samples[-1])
            await asyncio.sleep(0.05)
        assert (await api.get(f"/api/v1/runs/{run_id}")).json()["status"] == "paused"  # nothing restarts by itself
        assert (await api.post(f"/api/v1/runs/{run_id}/resume")).status_code == 200
        state = await deployment.until_over(api, run_id, RUN_WAIT_S)
        stored = (await api.get(f"/api/v1/runs/{run_id}/steps")).json()
    await asyncio.sleep(0.5)  # the site's report of the wall as the last step left it
    _assert_built(deployment, state, stored, steps)


async def test_an_achiever_killed_mid_move_and_started_again_finishes_the_run_on_the_same_site(deployment):
    async with deployment.api() as api:
        run_id, steps = await deployment.post_run(api, blocks=1)
        # Block100 released on the wall, the arm on its way up from it (step 9, the retreat).
        await deployment.until_moving(RELEASE_STEP + 1, 0.05, RUN_WAIT_S)
        deployment.kill("achiever")
        killed_at = time.monotonic()
        await asyncio.sleep(0.3)  # the site's report after the release
        placed_before = deployment.blocks()[0]
        assert placed_before["placed"], placed_before
        deployment.start_achiever()
        state = await deployment.until_over(api, run_id, RUN_WAIT_S)
        print(f"run {state['status']} {time.monotonic() - killed_at:.1f} s after the kill")
        stored = (await api.get(f"/api/v1/runs/{run_id}/steps")).json()
    await asyncio.sleep(0.5)  # the site's report of the wall as the last step left it
    _assert_built(deployment, state, stored, steps)
    placed_after = deployment.blocks()[0]
    moved_mm = np.linalg.norm(np.subtract(placed_after["position_m"], placed_before["position_m"])) * 1000.0
    assert moved_mm < 0.01 and placed_after["yaw_error_deg"] == pytest.approx(placed_before["yaw_error_deg"], abs=1e-6)
    assert deployment.logs()["achiever"].count("Traceback") == 0


@pytest.mark.parametrize("time_scale", [SLOW_TIME_SCALE])
async def test_the_simulated_site_killed_mid_move_and_started_again_resumes_with_the_placed_block_there(deployment):
    async with deployment.api() as api:
        run_id, steps = await deployment.post_run(api, blocks=1)
        # Block100 released on the wall, the arm on its way up from it (step 9, the retreat), and the site's
        # files keeping it placed (the site keeps them every 0.2 s): then the site dies.
        await deployment.until_moving(RELEASE_STEP + 1, 0.05, RUN_WAIT_S)
        deadline = time.monotonic() + 5.0
        while not deployment.blocks()[0]["placed"]:
            assert time.monotonic() < deadline, ("the site did not keep block100 placed", deployment.blocks()[0])
            await asyncio.sleep(0.02)
        deployment.kill("site")
        placed_before = deployment.blocks()[0]  # as the killed site last kept it
        retreat = (await deployment.next_sample()).commands[RELEASE_STEP + 1]
        if retreat != "running":  # the host too slow to kill it mid-move: no resume to check
            pytest.skip(f"the site was killed after the retreat ({retreat}), not in the middle of it")
        # The same arguments, its --state file among them. The gateway's retreat goes on once RSI is back: on a
        # fresh site (no --state) the run completes too, with block100 back in the staging area.
        deployment.start_site()
        state = await deployment.until_over(api, run_id, RUN_WAIT_S)
        stored = (await api.get(f"/api/v1/runs/{run_id}/steps")).json()
    await asyncio.sleep(0.5)  # the site's report of the wall as the last step left it
    assert "the simulated site resumed" in deployment.logs()["site"]
    _assert_built(deployment, state, stored, steps)
    placed_after = deployment.blocks()[0]
    moved_mm = np.linalg.norm(np.subtract(placed_after["position_m"], placed_before["position_m"])) * 1000.0
    assert moved_mm < 0.01 and placed_after["yaw_error_deg"] == pytest.approx(placed_before["yaw_error_deg"], abs=1e-6)
