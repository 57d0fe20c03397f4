"""Simulation commands: ``insitu sim assemble``, the first paper's whole loop, headless.

``insitu sim assemble --design DESIGN.json [--seed N] [--move-block NAME] [--time-scale S] [--blocks N] --json``
builds the design's wall (or its first N blocks) with the simulated KUKA over RSI, the simulated base
camera, the pose worker, the plan achiever and the gateway, and prints ``{"blocks_planned",
"blocks_placed", "mean_position_error_mm", "max_position_error_mm", "max_yaw_error_deg", "wall_clock_s",
...}``, the errors measured in the simulator's truth against the design. With ``--stream-to URL
--robot-id N --robot-token T`` the base camera streams its frames to that insitu over the robot
WebSocket and the poses come from its pose worker (the site needs the building marker surveyed). Exit 0
when every planned block was placed, 1 otherwise; bad input is a message on stderr and exit 2.

``insitu sim kuka --rsi-host H --rsi-port N [--time-scale S] [--cycle-ms 4|12] [--seconds T]`` runs the
simulated KR 120 controller alone, its RSI session sending to the gateway at ``H:N`` (``insitu worker
gateway``). Its tool starts where the assembly simulation's does; when the session stops for late replies
(no gateway yet, or one restarting) it starts it again a second later, as an operator would.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from app.core.problems import InputError


def _assemble(args: argparse.Namespace) -> int:
    from app.cli import emit_json
    from sim.assembly import SimulationConfig, assemble
    from sim.base_camera import StreamTarget

    try:
        design_json = json.loads(Path(args.design).read_text())
    except json.JSONDecodeError as exc:
        raise InputError.at(f"{args.design} is not JSON", f"{exc.msg} (line {exc.lineno})") from exc
    if not args.time_scale > 0:
        raise InputError.at("Invalid simulation", "must be positive", "time_scale")
    if args.blocks is not None and args.blocks < 1:
        raise InputError.at("Invalid simulation", "must be at least 1", "blocks")
    stream = None
    if args.stream_to:
        if args.robot_id is None or not args.robot_token:
            raise InputError.at("Invalid simulation", "--stream-to needs --robot-id and --robot-token", "stream_to")
        stream = StreamTarget(args.stream_to, args.robot_id, args.robot_token)
    config = SimulationConfig(
        time_scale=args.time_scale, seed=args.seed, move_block=args.move_block, block_limit=args.blocks, stream=stream
    )
    with tempfile.TemporaryDirectory() as tmp:
        result = assemble(design_json, config, Path(tmp) / "run.json")
    if args.json:
        emit_json(result.summary())
    else:
        print(
            f"{result.blocks_placed}/{result.blocks_planned} blocks placed in {result.wall_clock_s:.1f} s; "
            f"position error mean {result.mean_position_error_mm:.2f} mm, max {result.max_position_error_mm:.2f} mm; "
            f"yaw error max {result.max_yaw_error_deg:.3f} deg ({result.status})"
        )
    return 0 if result.blocks_placed == result.blocks_planned else 1


def _kuka(args: argparse.Namespace) -> int:
    import time

    from app.geometry.transforms import inv
    from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
    from sim.assembly import START_T_BASE_TCP
    from sim.kuka import ControllerConfig, SimulatedKukaController
    from sim.world import SimClock

    if not args.time_scale > 0:
        raise InputError.at("Invalid simulation", "must be positive", "time_scale")
    if args.cycle_ms not in (4, 12):
        raise InputError.at("Invalid simulation", "RSI cycles are 4 or 12 ms", "cycle_ms")
    q0 = KR_ARM.ik(START_T_BASE_TCP @ inv(KR_GRIPPER.T_flange_tcp))
    controller = SimulatedKukaController(
        KR_ARM,
        KR_GRIPPER.T_flange_tcp,
        q0,
        (args.rsi_host, args.rsi_port),
        SimClock(args.time_scale),
        ControllerConfig(cycle_s=args.cycle_ms / 1000.0),
    ).start()
    print(f"insitu: simulated KUKA sending RSI to {args.rsi_host}:{args.rsi_port}", flush=True)
    deadline = None if args.seconds is None else time.monotonic() + args.seconds
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(1.0)
            if controller.fault is not None:
                print(f"insitu: {controller.fault}; restarting the RSI session", flush=True)
                controller.start()
    except KeyboardInterrupt:
        pass
    finally:
        controller.close()
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``insitu sim assemble`` and ``insitu sim kuka``."""
    sim = sub.add_parser("sim", help="simulations of the robots at work")
    sim_sub = sim.add_subparsers(dest="sim_command", required=True, metavar="SIMULATION")
    assemble = sim_sub.add_parser("assemble", help="build a wall design with the simulated KUKA and camera")
    assemble.add_argument("--design", required=True, help="wall design JSON (docs/wall-design.md)")
    assemble.add_argument("--seed", type=int, default=0, help="camera noise seed")
    assemble.add_argument("--move-block", help="move this staged block (e.g. block105) during the run")
    assemble.add_argument(
        "--time-scale", type=float, default=8.0, help="simulated seconds per wall second (1: real time)"
    )
    assemble.add_argument("--blocks", type=int, help="build only the first N blocks of the sequence")
    assemble.add_argument(
        "--stream-to", metavar="URL", help="stream the base camera to this insitu API; poses from its pose worker"
    )
    assemble.add_argument("--robot-id", type=int, help="with --stream-to: the KUKA's robot id")
    assemble.add_argument("--robot-token", help="with --stream-to: that robot's token")
    assemble.add_argument("--json", action="store_true", help="print the result as JSON")
    assemble.set_defaults(handler=_assemble)
    kuka = sim_sub.add_parser("kuka", help="run the simulated KUKA controller alone, sending RSI to a gateway")
    kuka.add_argument("--rsi-host", default="127.0.0.1", help="the gateway's RSI address")
    kuka.add_argument("--rsi-port", type=int, required=True, help="the gateway's RSI UDP port")
    kuka.add_argument("--time-scale", type=float, default=1.0, help="simulated seconds per wall second")
    kuka.add_argument("--cycle-ms", type=int, default=12, help="the RSI cycle, 4 or 12 ms")
    kuka.add_argument("--seconds", type=float, help="stop after this many wall seconds (default: run until killed)")
    kuka.set_defaults(handler=_kuka)
