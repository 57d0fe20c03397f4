"""Simulation commands: ``insitu sim assemble``, the first paper's whole loop, headless.

``insitu sim assemble --design DESIGN.json [--seed N] [--move-block NAME] [--time-scale S] [--blocks N] --json``
builds the design's wall (or its first N blocks) with the simulated KUKA over RSI, the simulated base
camera, the pose worker, the plan achiever and the gateway, and prints ``{"blocks_planned",
"blocks_placed", "mean_position_error_mm", "max_position_error_mm", "max_yaw_error_deg", "wall_clock_s",
...}``, the errors measured in the simulator's truth against the design. With ``--stream-to URL
--robot-id N --robot-token T`` the base camera streams its frames to that insitu over the robot
WebSocket and the poses come from its pose worker (the site needs the building marker surveyed). Exit 0
when every planned block was placed, 1 otherwise; bad input is a message on stderr and exit 2.

``insitu sim kuka --rsi-host H --rsi-port N [--time-scale S] [--cycle-ms 4|12] [--correction RKorr|AK]
[--holdon] [--seconds T] [--design DESIGN.json --stream-to URL --robot-id N --robot-token T [--report FILE]]``
runs the simulated KR C4 controller of the KR 120 alone, its RSI session sending
to the sensor at ``H:N`` (``insitu worker gateway``, or a public RSI driver: ``--correction AK --holdon``
is kroshu's configuration, ``--correction AK`` ROS-Industrial's). Its tool starts where the assembly
simulation's does. When RSI stops (late replies, a correction over the limit, the sensor's Stop) it says
why and stays stopped, as a KR C4 does, until the operator types ``restart`` on its standard input or,
with ``--robot-id N``, restarts it through the API (``POST /api/v1/robots/N/rsi/restart``, which reaches it
over the deployment's broker, ``INSITU_BROKER_URL``). With ``--design`` it is the design's whole simulated
site (``sim/kuka_site.py``): the arm moves the staged blocks, and the base camera streams its frames to the
API as robot N, for the distributed achiever (``insitu worker achiever``, ``INSITU_ACHIEVER_ROBOT_ID``);
``--report`` keeps where the blocks stand against the design in a JSON file, ``--state FILE`` the site itself
(blocks, arm axes, gripper; ``sim.site_state``): killed and started again with the same ``--state``, it
resumes on the same site, placed blocks where they were (without it, on a fresh one: every block staged, the
arm at its start pose).

``insitu sim drive --ifc FILE.ifc --storey NAME --to X Y YAW_DEG [--from X Y YAW_DEG] [--seed N]
[--obstacle X Y W D ...] [--resolution M] --json`` drives the simulated Scout 2.0 headless (on simulated
time, as fast as the host goes) to the goal on the storey's BIM map, with unmapped box obstacles (a
pallet: centre, width along x, depth along y, metres) in the simulated site, and prints ``{"reached",
"reason", "path_length_m", "time_s", "min_clearance_m", "final_pose_error_m", "final_yaw_error_deg",
...}`` measured in the simulation's truth (``sim/driving.py``). Without ``--from`` it starts near the
storey's middle where it can turn in place. Exit 0 when it reached the goal, 1 otherwise.

``insitu sim inspect --ifc FILE.ifc [--items GUID,...] [--missing-share 0.3] [--distractors N] [--seed N]
[--detector simulated|yolo] [--navigation gateway|placed] --json`` runs a whole inspection mission headless
(``sim/inspection_mission.py``) and prints each item's status against the site's truth with Table III's
numbers, the detector alone (``yolo_only``, whichever detector ran: ``detector`` names it) against the pipeline.
Exit 0 when every item's status is right, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from app.core.problems import InputError

if TYPE_CHECKING:
    from sim.kuka import ControllerConfig, SimulatedKukaController
    from sim.kuka_site import KukaSite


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
    import sys
    import threading
    import time

    from app.geometry.transforms import inv
    from app.robots.arm.kinematics import KR_ARM, KR_GRIPPER
    from app.robots.arm.rsi import CorrectionMode
    from sim.assembly import START_T_BASE_TCP
    from sim.kuka import ControllerConfig, SimulatedKukaController, obey_operator
    from sim.world import SimClock

    if not args.time_scale > 0:
        raise InputError.at("Invalid simulation", "must be positive", "time_scale")
    if args.cycle_ms not in (4, 12):
        raise InputError.at("Invalid simulation", "RSI cycles are 4 or 12 ms", "cycle_ms")
    config = ControllerConfig(
        cycle_s=args.cycle_ms / 1000.0, correction_mode=CorrectionMode(args.correction), holdon=args.holdon
    )
    site = _kuka_site(args, config)
    if site is None:
        q0 = KR_ARM.ik(START_T_BASE_TCP @ inv(KR_GRIPPER.T_flange_tcp))
        rsi_address = (args.rsi_host, args.rsi_port)
        controller = SimulatedKukaController(
            KR_ARM, KR_GRIPPER.T_flange_tcp, q0, rsi_address, SimClock(args.time_scale), config
        ).start()
    else:
        controller = site.controller
    print(f"insitu: simulated KUKA sending RSI to {args.rsi_host}:{args.rsi_port}", flush=True)

    def operator() -> None:
        try:
            for line in sys.stdin:
                print(f"insitu: {obey_operator(controller, line)}", flush=True)
        except (OSError, ValueError):  # no standard input to read
            return

    threading.Thread(target=operator, name="sim-kuka-operator", daemon=True).start()
    if args.robot_id is not None:
        _obey_api_restarts(controller, args.robot_id)
    deadline = None if args.seconds is None else time.monotonic() + args.seconds
    told = None
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2)
            if controller.fault is not None and controller.fault != told:
                print(f"insitu: {controller.fault}; type restart to start RSI again", flush=True)
            told = controller.fault
            if site is not None:
                site.keep()
    except KeyboardInterrupt:
        pass
    finally:
        (controller if site is None else site).close()
    return 0


def _kuka_site(args: argparse.Namespace, config: ControllerConfig) -> KukaSite | None:
    """With ``--design``: the design's simulated site (``sim.kuka_site``) streaming its base camera, started."""
    from sim.base_camera import StreamTarget
    from sim.kuka_site import KukaSite

    if args.design is None:
        return None
    if not args.stream_to or args.robot_id is None or not args.robot_token:
        raise InputError.at("Invalid simulation", "--design needs --stream-to, --robot-id and --robot-token", "design")
    design_json = json.loads(Path(args.design).read_text())
    target = StreamTarget(args.stream_to, args.robot_id, args.robot_token)
    report, state = (None if path is None else Path(path) for path in (args.report, args.state))
    try:
        site = KukaSite(
            design_json, (args.rsi_host, args.rsi_port), target, config, args.time_scale, args.seed, report, state
        )
    except ValueError as exc:  # a state file of another design's site
        raise InputError.at("Invalid simulation", str(exc), "state") from exc
    if site.resumed:
        print(f"insitu: the simulated site resumed as {state} keeps it", flush=True)
    return site.start()


def _obey_api_restarts(controller: SimulatedKukaController, robot_id: int) -> None:
    """Follow robot ``robot_id``'s controller topic on the deployment's broker, on a daemon thread."""
    import asyncio
    import threading

    from app.core.broker import create_broker
    from app.core.settings import get_settings
    from app.robots.arm.rsi import controller_topic
    from sim.kuka import obey_restarts

    settings = get_settings()
    topic = controller_topic(settings.key_prefix, robot_id)

    async def follow() -> None:
        subscribed = asyncio.Event()
        obeying = asyncio.create_task(obey_restarts(create_broker(settings.broker_url), topic, controller, subscribed))
        await subscribed.wait()
        print(f"insitu: RSI restarts of robot {robot_id} obeyed from {topic}", flush=True)
        await obeying

    threading.Thread(target=lambda: asyncio.run(follow()), name="sim-kuka-api-restarts", daemon=True).start()


def _drive(args: argparse.Namespace) -> int:
    import math

    from app.bim.ifc import read_ifc
    from app.bim.maps import occupancy_grid
    from app.cli import emit_json
    from app.robots.scout.drive import Pose2D
    from sim.driving import drive
    from sim.scout import Box

    def pose(values: list[float], name: str) -> Pose2D:
        if not all(math.isfinite(v) for v in values):
            raise InputError.at("Invalid drive", "must be finite numbers", name)
        return Pose2D(values[0], values[1], math.radians(values[2]))

    obstacles = []
    for k, (x, y, width, depth) in enumerate(args.obstacle or []):
        if not (width > 0 and depth > 0 and math.isfinite(x) and math.isfinite(y)):
            raise InputError.at("Invalid drive", "a box needs a finite centre and a positive size", "obstacle", k)
        obstacles.append(Box(x, y, width, depth))
    if not 0.01 <= args.resolution <= 0.5:
        raise InputError.at("Invalid drive", "must be within 0.01 .. 0.5 m", "resolution")
    grid = occupancy_grid(read_ifc(args.ifc), args.storey, resolution_m=args.resolution)
    start = None if args.start is None else pose(args.start, "from")
    result = drive(grid, pose(args.to, "to"), start, obstacles, seed=args.seed)
    if args.json:
        emit_json(result.summary())
    else:
        outcome = "reached" if result.reached else f"failed ({result.reason})"
        print(
            f"{outcome} after {result.path_length_m:.2f} m in {result.time_s:.1f} s; final error "
            f"{result.final_pose_error_m * 100:.1f} cm, {result.final_yaw_error_deg:.2f} deg; "
            f"least clearance {result.min_clearance_m * 100:.1f} cm"
        )
    return 0 if result.reached else 1


def _inspect(args: argparse.Namespace) -> int:
    from app.bim.ifc import read_ifc
    from app.cli import emit_json
    from sim.inspection_mission import YoloDetector, inspect_mission, trained_task_detectors

    if not 0.0 <= args.missing_share <= 1.0:
        raise InputError.at("Invalid inspection", "must be within 0 .. 1", "missing_share")
    if args.distractors < 0:
        raise InputError.at("Invalid inspection", "must be at least 0", "distractors")
    guids = [g for g in (args.items or "").split(",") if g] or None
    result = inspect_mission(
        read_ifc(args.ifc),
        guids,
        storey=args.storey,
        missing_share=args.missing_share,
        distractors=args.distractors,
        seed=args.seed,
        detector=YoloDetector.of_task("installation") if args.detector == "yolo" else None,
        navigation=args.navigation,
        task_detectors=trained_task_detectors() if args.detector == "yolo" else None,  # wall cracks, when trained
    )
    if args.json:
        emit_json(result)
    else:
        print(
            f"{result['status_accuracy']:.0%} of {len(result['items'])} items right ({result['detector']} detector, "
            f"{result['navigation']} navigation); {result['false_detections_after_filter']} false detections, "
            f"{result['misdetections']} misdetections; mean localisation error {result['mean_localisation_error_m']} m"
        )
        if result["uninspectable"]:
            print(
                f"{len(result['uninspectable'])} not inspected, no ground robot can (a skylight): "
                f"{', '.join(result['uninspectable'])}; {result['status_accuracy_inspectable']:.0%} of the others right"
            )
    return 0 if result["status_accuracy"] == 1.0 else 1


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``insitu sim assemble``, ``insitu sim kuka`` and ``insitu sim drive``."""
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
    kuka.add_argument(
        "--correction", choices=("RKorr", "AK"), default="RKorr", help="Cartesian (RKorr) or axis (AK) corrections"
    )
    kuka.add_argument("--holdon", action="store_true", help="a missed reply repeats the last correction")
    kuka.add_argument("--robot-id", type=int, help="obey this robot's RSI restarts from the API (over the broker)")
    kuka.add_argument("--seconds", type=float, help="stop after this many wall seconds (default: run until killed)")
    kuka.add_argument("--design", help="with the simulated site of this wall design, its base camera streaming")
    kuka.add_argument("--stream-to", help="with --design: the insitu API (http URL) the base camera streams to")
    kuka.add_argument("--robot-token", help="with --design: the KUKA's robot token (its id is --robot-id)")
    kuka.add_argument("--seed", type=int, default=0, help="with --design: camera noise seed")
    kuka.add_argument("--report", help="with --design: keep where the blocks stand against the design in this JSON")
    kuka.add_argument(
        "--state", help="with --design: keep the site (blocks, arm, gripper) in this JSON and resume from it when there"
    )
    kuka.set_defaults(handler=_kuka)
    scout = sim_sub.add_parser("drive", help="drive the simulated Scout to a goal on a storey of an IFC model")
    scout.add_argument("--ifc", required=True, help="the IFC model")
    scout.add_argument("--storey", required=True, help="the storey's name")
    scout.add_argument(
        "--to", nargs=3, type=float, required=True, metavar=("X_M", "Y_M", "YAW_DEG"), help="goal, building frame"
    )
    scout.add_argument(
        "--from",
        dest="start",
        nargs=3,
        type=float,
        metavar=("X_M", "Y_M", "YAW_DEG"),
        help="start, building frame (default: a free cell near the storey's middle)",
    )
    scout.add_argument("--seed", type=int, default=0, help="odometry and lidar noise seed")
    scout.add_argument(
        "--obstacle",
        nargs=4,
        type=float,
        action="append",
        metavar=("X_M", "Y_M", "W_M", "D_M"),
        help="a box the map lacks (centre, size along x and y); repeat for more",
    )
    scout.add_argument("--resolution", type=float, default=0.05, help="map cell size, metres")
    scout.add_argument("--json", action="store_true", help="print the result as JSON")
    scout.set_defaults(handler=_drive)
    inspect = sim_sub.add_parser("inspect", help="a whole inspection mission headless on a simulated storey")
    inspect.add_argument("--ifc", required=True, help="the IFC model")
    inspect.add_argument("--items", help="checklist: comma-separated IfcGuids (default: every component of the storey)")
    inspect.add_argument("--storey", help="the storey (default: the one storey with components)")
    inspect.add_argument("--missing-share", type=float, default=0.3, help="share of components not installed")
    inspect.add_argument("--distractors", type=int, default=3, help="thermostats on walls the BIM does not list")
    inspect.add_argument("--seed", type=int, default=0, help="site, detector and robot noise seed")
    inspect.add_argument(
        "--detector", choices=("simulated", "yolo"), default="simulated",
        help="simulated: a seeded noise model, not a trained detector; yolo: the installation task's weights",
    )  # fmt: skip
    inspect.add_argument(
        "--navigation", choices=("gateway", "placed"), default="gateway",
        help="gateway: drive through the Scout gateway; placed: set the Scout at each goal (the pipeline alone)",
    )  # fmt: skip
    inspect.add_argument("--json", action="store_true", help="print the result as JSON")
    inspect.set_defaults(handler=_inspect)
