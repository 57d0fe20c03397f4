"""The first paper's whole online loop in simulation: design -> plan -> a wall built by a simulated KUKA.

Everything a real site would run, joined by the real protocols: the simulated KUKA controller
(:mod:`sim.kuka`) exchanges RSI datagrams over UDP on loopback with the robot gateway
(:mod:`workers.gateway.kuka`); the base camera renders the site (:mod:`sim.scene`) and a pose source
(:mod:`sim.base_camera`: estimated here, or streamed to the API's pose worker like a real robot's camera)
turns each frame into ``T_base_<frame>``; the plan achiever (:mod:`app.assembly.achiever`) reads the
plan one step at a time. One :class:`sim.world.SimClock` paces them all, so a whole wall builds in a few
minutes.

Test hooks: ``move_block`` moves a staged block while the robot places the block before it (Fig. 7 e-h);
``crash_after_step`` kills the achiever and the gateway after that step and starts new ones on the stored
run (saved as JSON after every step), which must resume and finish the same wall.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.assembly.achiever import AchieverConfig, PlanAchiever, RunState, RunStatus, StepRecord
from app.assembly.design import WallDesign, parse_design
from app.assembly.layout import lay_out
from app.assembly.plan_format import Blank, Comment, Goto, Instruction, Plan, emit_instruction
from app.assembly.sequence import APPROACH_M, assembly_sequence, generate_plan, staged_blocks
from app.assembly.site import free_place, reach_reason, site_for_wall
from app.geometry.transforms import T_from_xyzabc, inv, rotation_angle_rad
from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
from sim.base_camera import BaseCameraPoses, StreamedCameraPoses, StreamTarget
from sim.kuka import ControllerConfig, SimulatedKukaController
from sim.scene import AssemblySite, site_for_design
from sim.world import SimClock
from workers.gateway.control import MotionLimits
from workers.gateway.kuka import GatewayConfig, KukaRsiGateway

START_T_BASE_TCP = T_from_xyzabc([1.2, -0.5, 0.6], [0.0, 0.0, 0.0])
"""Where the tool waits before the run: gripper down, above the middle of the work area."""
MOVED_BLOCK_T_BUILDING = T_from_xyzabc([1.1, -0.78, 0.01], [35.0, 0.0, 0.0])
"""Where the ``move_block`` hook puts the block when that spot is free (the paper's wall: between the marker
and the staging area); otherwise the nearest usable free place (:func:`app.assembly.site.free_place`)."""
JOINT_LIMIT_MARGIN_DEG = 1.0  # an axis this close to its limit is reported as at it
SITE_LIMITS = MotionLimits(
    workspace_min_m=(-0.5, -2.0, -0.02),
    workspace_max_m=(2.6, 1.5, 1.5),
    max_linear_speed_m_s=1.5,
    max_linear_accel_m_s2=3.0,
)


@dataclass(frozen=True)
class SimulationConfig:
    """``time_scale``: simulated seconds per wall second; ``cycle_s``: the RSI cycle; ``seed``: camera
    noise; ``max_pose_age_s``: the achiever's freshness bound (simulated seconds)."""

    time_scale: float = 8.0
    cycle_s: float = 0.012
    seed: int = 0
    max_pose_age_s: float = 4.0
    pose_after_step_start: bool = False  # each Goto waits for a frame taken after it began
    move_block: str | None = None
    crash_after_step: int | None = None
    block_limit: int | None = None  # build only the first N blocks of the sequence (shorter tests)
    stream: StreamTarget | None = None  # send the base camera's frames to this API instead of estimating here
    timeout_s: float = 900.0  # wall seconds before the run is given up
    pose_timeout_s: float = 30.0  # simulated seconds a step waits for a frame's pose before the run pauses
    rsi_restarts: int = 20  # times the simulation's operator restarts RSI after it stopped (then the run pauses)


@dataclass
class JsonRunStore:
    """The run as the achiever leaves it after each step, in a JSON file (a crash loses nothing)."""

    path: Path

    def save(self, run: RunState, _record: StepRecord | None = None) -> None:
        body = {
            "status": str(run.status),
            "last_completed_step": run.last_completed_step,
            "error": run.error,
            "records": [asdict(r) for r in run.records],
        }
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(body))
        tmp.replace(self.path)

    def load(self) -> RunState:
        body = json.loads(self.path.read_text())
        return RunState(
            RunStatus(body["status"]),
            int(body["last_completed_step"]),
            [StepRecord(**r) for r in body["records"]],
            body["error"],
        )


@dataclass
class AssemblyResult:
    """What ``insitu sim assemble`` prints (errors in the simulator's truth against the design)."""

    blocks_planned: int
    blocks_placed: int
    mean_position_error_mm: float
    max_position_error_mm: float
    max_yaw_error_deg: float
    wall_clock_s: float
    status: str = ""
    pose_wait_wall_s: float = 0.0  # the share of the wall clock the achiever spent waiting for poses
    simulated_s: float = 0.0
    camera_frames: int = 0
    late_rsi_replies: int = 0
    rsi_restarts: int = 0  # times RSI stopped (late replies) and the simulation's operator restarted it
    per_block: list[dict[str, Any]] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """The CLI's JSON: the six fields the issue names, then the diagnostics."""
        out = asdict(self)
        out.pop("per_block")
        return out


def first_blocks_steps(plan: Plan, block_limit: int | None) -> list[Instruction]:
    """The plan's steps for its first ``block_limit`` blocks (all when None): the generated plan opens
    each block's steps with a comment naming it (``app.assembly.sequence``)."""
    steps: list[Instruction] = []
    blocks = 0
    for entry in plan.entries:
        if isinstance(entry, Comment):
            blocks += 1
            if block_limit is not None and blocks > block_limit:
                break
        elif not isinstance(entry, Blank):
            steps.append(entry)
    return steps


def placement_errors(design: WallDesign, site: AssemblySite, block_limit: int | None = None) -> list[dict[str, Any]]:
    """Per planned wall block (the first ``block_limit`` of the sequence): which staged block went
    there, its position (mm) and yaw (deg) errors in the simulator's truth; ``placed`` false for blocks
    the run did not place."""
    layout = lay_out(design)
    order = assembly_sequence(layout)
    staging = staged_blocks(design, len(order))
    order, staging = order[:block_limit], staging[:block_limit]
    truth = site.world.block_poses()
    rows = []
    for wall_index, staged in zip(order.tolist(), staging, strict=True):
        T_design = layout.T_building_block(wall_index)
        T_true, state = truth[staged.frame]
        along, across, vertical = (T_design[:3, :3].T @ (T_true[:3, 3] - T_design[:3, 3])) * 1000.0
        yaw = math.degrees(math.atan2(T_true[1, 0], T_true[0, 0]) - math.atan2(T_design[1, 0], T_design[0, 0]))
        rows.append(
            {
                "wall_block": layout.names[wall_index],
                "staged_block": staged.frame,
                "placed": state == "placed",
                "position_error_mm": float(np.linalg.norm(T_true[:3, 3] - T_design[:3, 3]) * 1000.0),
                "yaw_error_deg": abs((yaw + 180.0) % 360.0 - 180.0),
                "error_along_across_vertical_mm": [float(along), float(across), float(vertical)],
                "position_m": T_true[:3, 3].tolist(),
                "grasp_offset_mm": (site.world.grasp_offsets_m.get(staged.frame, np.full(3, np.nan)) * 1000).tolist(),
            }
        )
    return rows


def explain_stopped_move(command: dict[str, Any], q: np.ndarray, T_base_tcp: np.ndarray, fault: str | None) -> str:
    """Why the arm (axes ``q``, tool at ``T_base_tcp``) did not complete ``command`` (an achiever command:
    ``{"kind": "move", "T_base_tcp"}``): RSI stopped (``fault``), the pose is out of reach or beyond the
    joint limits, an axis stands at its limit, or else how far from the target the tool stopped."""
    if fault is not None:
        return fault
    if command.get("kind") != "move":
        return ""
    T_target = np.asarray(command["T_base_tcp"], dtype=float)
    unreachable = reach_reason(KR_ARM, KR_GRIPPER, T_target)
    if unreachable:
        return f"unreachable pose: {unreachable}"
    limits = KR_ARM.joint_limits_rad
    at_limit = [
        f"A{i + 1} at {math.degrees(q[i]):.1f} deg (limit {math.degrees(limits[i, k]):.0f})"
        for i in range(6)
        for k in (0, 1)
        if abs(q[i] - limits[i, k]) < math.radians(JOINT_LIMIT_MARGIN_DEG)
    ]
    off_mm = float(np.linalg.norm(T_base_tcp[:3, 3] - T_target[:3, 3]) * 1000.0)
    off_deg = math.degrees(rotation_angle_rad(T_base_tcp[:3, :3], T_target[:3, :3]))
    where = f"the tool stopped {off_mm:.1f} mm and {off_deg:.2f} deg from the target"
    return f"joint limit: {', '.join(at_limit)}; {where}" if at_limit else where


class AssemblySimulation:
    """One simulated assembly: site, controller, gateway, camera poses and achiever, wired together."""

    def __init__(self, design_json: Any, config: SimulationConfig, store_path: Path) -> None:
        design = parse_design(design_json)
        self.design = design
        self.config = config
        self.plan = generate_plan(design, lay_out(design))
        self.steps = first_blocks_steps(self.plan, config.block_limit)
        self.site = site_for_design(design)
        self.clock = SimClock(config.time_scale)
        self.store = JsonRunStore(store_path)
        self.gateway = self._new_gateway(port=0)
        q0 = KR_ARM.ik(START_T_BASE_TCP @ inv(KR_GRIPPER.T_flange_tcp))
        self.controller = SimulatedKukaController(
            KR_ARM,
            KR_GRIPPER.T_flange_tcp,
            q0,
            self.gateway.address,
            self.clock,
            ControllerConfig(cycle_s=config.cycle_s),
            listener=self.site.world,
        )
        self.poses: BaseCameraPoses = (
            BaseCameraPoses(self.site, design_json, self.clock, config.seed)
            if config.stream is None
            else StreamedCameraPoses(self.site, design_json, self.clock, config.seed, config.stream)
        )
        self.achiever = self._new_achiever(RunState())
        self.pose_wait_s = 0.0
        self.rsi_faults: list[str] = []  # when RSI stopped and why, each time the operator restarted it
        self.earlier_late_replies = 0  # late replies of the RSI sessions before the current one
        self._moved = False

    def _new_gateway(self, port: int) -> KukaRsiGateway:
        gateway_config = GatewayConfig(cycle_s=self.config.cycle_s, port=port, limits=SITE_LIMITS)
        return KukaRsiGateway(gateway_config).start()

    def _new_achiever(self, run: RunState) -> PlanAchiever:
        achiever_config = AchieverConfig(
            max_pose_age_s=self.config.max_pose_age_s,
            pose_after_step_start=self.config.pose_after_step_start,
            pose_timeout_s=self.config.pose_timeout_s,
        )
        return PlanAchiever(
            self.steps,
            run,
            self.poses,
            self.gateway,
            self.clock.now_s,
            achiever_config,
            self.store.save,
            explain_stop=self.explain_stop,
        )

    def explain_stop(self, command_id: int, command: dict[str, Any]) -> str:
        """Why the simulated arm did not complete ``command`` (gateway id ``command_id``), which the gateway
        stopped (:func:`explain_stopped_move`)."""
        return explain_stopped_move(command, self.controller.q, self.controller.T_base_tcp(), self.controller.fault)

    def _move_block_hook(self) -> None:
        """Move the chosen staged block while the robot is still busy with the block before it."""
        name = self.config.move_block
        if name is None or self._moved:
            return
        first_pick = next(i for i, s in enumerate(self.steps) if isinstance(s, Goto) and s.frame == name)
        if self.achiever.run.last_completed_step >= max(first_pick - 6, 0):
            self.site.world.move_block(name, self.moved_block_T_building())
            self._moved = True

    def moved_block_T_building(self) -> np.ndarray:
        """Where the ``move_block`` hook puts the block (its centre, building frame)."""
        layout = lay_out(self.design)
        wall = (layout.names, layout.boxes())
        site = site_for_wall(wall[1])
        taken = [T[:2, 3] for n, (T, state) in self.site.world.block_poses().items() if n != self.config.move_block]
        yaw = math.degrees(math.atan2(MOVED_BLOCK_T_BUILDING[1, 0], MOVED_BLOCK_T_BUILDING[0, 0]))
        h = self.design.block.height_m
        T_marker = free_place(
            site, wall, np.array(taken), self.design.block, APPROACH_M, MOVED_BLOCK_T_BUILDING[:2, 3], yaw
        )
        return T_marker @ T_from_xyzabc([0.0, 0.0, -h / 2], [0.0, 0.0, 0.0])

    def _crash_and_restart(self) -> None:
        """Kill the achiever and the gateway mid-run; new ones resume from the stored run."""
        port = self.gateway.address[1]
        self.pose_wait_s += self.achiever.pose_wait_s
        self.gateway.close()
        self.achiever = None  # type: ignore[assignment]  # the process is gone
        self.gateway = self._new_gateway(port)
        # Until the new gateway answers, the controller may count enough late replies to stop RSI: then the
        # operator restarts the RSI program.
        deadline = time.monotonic() + 5.0
        while self.gateway.cycles == 0 and time.monotonic() < deadline:
            if self.controller.fault is not None:
                self.controller.start()
            time.sleep(0.01)
        self.achiever = self._new_achiever(self.store.load())
        self.achiever.start()

    def start(self) -> None:
        """Bring the site up: the camera process (it sees the site once), then the RSI session."""
        self.poses.start()
        self.controller.start()

    def close(self) -> None:
        """Shut the camera, the controller and the gateway down."""
        self.poses.close()
        self.controller.close()
        self.gateway.close()

    def run(self) -> AssemblyResult:
        """Build the wall; returns the placement errors and timings."""
        started = time.monotonic()
        self.start()
        try:
            self.achiever.start()
            crashed = self.config.crash_after_step is None
            while not self.achiever.done and time.monotonic() - started < self.config.timeout_s:
                self.achiever.tick()
                self._move_block_hook()
                if not crashed and self.achiever.run.last_completed_step >= self.config.crash_after_step:
                    crashed = True
                    self._crash_and_restart()
                self._operator_watches_rsi()
                if self.achiever.run.status == RunStatus.paused:
                    break
                time.sleep(0.002)
            else:
                if not self.achiever.done:
                    self.achiever.run.error = self._given_up()
        finally:
            self.close()
        self.pose_wait_s += self.achiever.pose_wait_s
        return self.result(time.monotonic() - started, str(self.achiever.run.status), self.achiever.run.error)

    def _operator_watches_rsi(self) -> None:
        """RSI stays stopped until an operator restarts it (the move in flight never completes): the
        simulation's operator restarts it up to ``rsi_restarts`` times (a starved host, not the robot, is
        what misses 100 replies in a row here), then the run pauses with the fault as its error."""
        fault = self.controller.fault
        if fault is None or self.achiever.run.status != RunStatus.running:
            return
        if len(self.rsi_faults) < self.config.rsi_restarts:
            self.rsi_faults.append(f"{self.clock.now_s():.1f} s: {fault}")
            self.earlier_late_replies += self.controller.late_replies  # a new session counts from 0
            self.controller.start()
            return
        self.achiever.run.status = RunStatus.paused
        self.achiever.run.error = f"step {self.achiever.next_step_index + 1}: {fault}"

    def _given_up(self) -> str:
        """What the run was doing when its wall-clock limit ran out."""
        index = self.achiever.next_step_index
        doing = "between steps"
        if index < len(self.steps):
            step = emit_instruction(self.steps[index])
            waiting = self.achiever.waiting_since_s
            doing = f"waiting {self.clock.now_s() - waiting:.1f} s for a pose" if waiting is not None else "in flight"
            doing = f"step {index + 1} ({step}) {doing}"
        return f"given up after {self.config.timeout_s:.0f} s (wall clock), {doing}"

    def result(self, wall_clock_s: float, status: str, error: str | None = None) -> AssemblyResult:
        """The placement errors of the wall as it stands, with the run's timings."""
        rows = placement_errors(self.design, self.site, self.config.block_limit)
        placed = [r for r in rows if r["placed"]]
        position = [r["position_error_mm"] for r in placed] or [math.nan]
        return AssemblyResult(
            blocks_planned=len(rows),
            blocks_placed=len(placed),
            mean_position_error_mm=float(np.mean(position)),
            max_position_error_mm=float(np.max(position)),
            max_yaw_error_deg=float(max((r["yaw_error_deg"] for r in placed), default=math.nan)),
            wall_clock_s=wall_clock_s,
            status=status + (f": {error}" if error else ""),
            pose_wait_wall_s=wall_clock_s * self.pose_wait_s / max(self.clock.now_s(), 1e-9),
            simulated_s=self.clock.now_s(),
            camera_frames=self.poses.frames_processed,
            late_rsi_replies=self.earlier_late_replies + self.controller.late_replies,
            rsi_restarts=len(self.rsi_faults),
            per_block=rows,
        )


def assemble(design_json: Any, config: SimulationConfig, store_path: Path) -> AssemblyResult:
    """Parse a design (``InputError`` when it is bad) and build it in simulation."""
    return AssemblySimulation(design_json, config, store_path).run()
