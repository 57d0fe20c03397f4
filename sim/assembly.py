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
from app.assembly.plan_format import Blank, Comment, Goto, Instruction, Plan
from app.assembly.sequence import assembly_sequence, generate_plan, staged_blocks
from app.geometry.transforms import T_from_xyzabc, inv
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
"""Where the ``move_block`` hook puts the block: a free spot between the marker and the staging area."""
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
        self._moved = False

    def _new_gateway(self, port: int) -> KukaRsiGateway:
        gateway_config = GatewayConfig(cycle_s=self.config.cycle_s, port=port, limits=SITE_LIMITS)
        return KukaRsiGateway(gateway_config).start()

    def _new_achiever(self, run: RunState) -> PlanAchiever:
        achiever_config = AchieverConfig(
            max_pose_age_s=self.config.max_pose_age_s, pose_after_step_start=self.config.pose_after_step_start
        )
        return PlanAchiever(
            self.steps, run, self.poses, self.gateway, self.clock.now_s, achiever_config, self.store.save
        )

    def _move_block_hook(self) -> None:
        """Move the chosen staged block while the robot is still busy with the block before it."""
        name = self.config.move_block
        if name is None or self._moved:
            return
        first_pick = next(i for i, s in enumerate(self.steps) if isinstance(s, Goto) and s.frame == name)
        if self.achiever.run.last_completed_step >= max(first_pick - 6, 0):
            self.site.world.move_block(name, MOVED_BLOCK_T_BUILDING)
            self._moved = True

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
                if self.achiever.run.status == RunStatus.paused:
                    break
                time.sleep(0.002)
        finally:
            self.close()
        self.pose_wait_s += self.achiever.pose_wait_s
        return self.result(time.monotonic() - started, str(self.achiever.run.status), self.achiever.run.error)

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
            late_rsi_replies=self.controller.late_replies,
            per_block=rows,
        )


def assemble(design_json: Any, config: SimulationConfig, store_path: Path) -> AssemblyResult:
    """Parse a design (``InputError`` when it is bad) and build it in simulation."""
    return AssemblySimulation(design_json, config, store_path).run()
