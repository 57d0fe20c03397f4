"""Simulation commands: ``insitu sim assemble``, the first paper's whole loop, headless.

``insitu sim assemble --design DESIGN.json [--seed N] [--move-block NAME] [--time-scale S] [--blocks N] --json``
builds the design's wall (or its first N blocks) with the simulated KUKA over RSI, the simulated base
camera, the pose worker, the plan achiever and the gateway, and prints ``{"blocks_planned",
"blocks_placed", "mean_position_error_mm", "max_position_error_mm", "max_yaw_error_deg", "wall_clock_s",
...}``, the errors measured in the simulator's truth against the design. With ``--stream-to URL
--robot-id N --robot-token T`` the base camera streams its frames to that insitu over the robot
WebSocket and the poses come from its pose worker (the site needs the building marker surveyed). Exit 0
when every planned block was placed, 1 otherwise; bad input is a message on stderr and exit 2.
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


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``insitu sim assemble``."""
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
