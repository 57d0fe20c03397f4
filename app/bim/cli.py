"""BIM commands: ``insitu bim components FILE.ifc`` lists what an IFC model holds to inspect.

Each sub-command of ``insitu bim`` has its own ``_add_<name>(bim_sub)`` below, called from ``register``.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from app.bim.goals import Goal


def _progress_on_stderr(done: int, total: int) -> None:
    sys.stderr.write(f"\r{done}/{total} elements")
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _components(args: argparse.Namespace) -> int:
    from app.bim.components import component_json
    from app.bim.ifc import read_ifc
    from app.cli import emit_json

    classes = [name.strip() for name in args.classes.split(",") if name.strip()] if args.classes else None
    building = read_ifc(args.file, classes=classes, progress=_progress_on_stderr if args.progress else None)
    components = [component_json(c) for c in building.components]
    for warning in building.warnings:
        print(f"warning: {warning['guid']} {warning['ifc_class']}: {warning['message']}", file=sys.stderr)
    if args.json:
        emit_json(
            {
                "schema": building.schema,
                "unit_scale_m": building.unit_scale_m,
                "storeys": [{"guid": s.guid, "name": s.name, "elevation_m": s.elevation_m} for s in building.storeys],
                "components": components,
            }
        )
        return 0
    print(
        f"{building.schema}, {building.unit_scale_m:g} m per unit, "
        f"storeys: {', '.join(s.name for s in building.storeys)}"
    )
    for c in components:
        x, y, z = c["position"]
        print(
            f"{c['guid']} {c['ifc_class']} {c['name']!r} on {c['storey']}: at ({x:.3f}, {y:.3f}, {z:.3f}) m, "
            f"{c['width']:.3f} x {c['height']:.3f} x {c['depth']:.3f} m, "
            f"facing ({c['normal'][0]:.3f}, {c['normal'][1]:.3f})"
        )
    return 0


def _add_components(bim_sub: argparse._SubParsersAction) -> None:
    components = bim_sub.add_parser(
        "components", help="doors, windows and wall-mounted items of an IFC file: position, size, face normal"
    )
    components.add_argument("file", help="IFC file (IFC2X3 or IFC4)")
    components.add_argument("--classes", help="comma-separated IFC classes, subclasses included (IfcDoor,IfcWindow)")
    components.add_argument("--progress", action="store_true", help="elements done / total on stderr")
    components.add_argument("--json", action="store_true")
    components.set_defaults(handler=_components)


def _map(args: argparse.Namespace) -> int:
    from app.bim.ifc import read_ifc
    from app.bim.maps import occupancy_grid, write_ros_map
    from app.cli import emit_json

    building = read_ifc(args.file, progress=_progress_on_stderr if args.progress else None)
    grid = occupancy_grid(building, args.storey, resolution_m=args.resolution, doors=args.doors)
    name = args.name or "".join(c if c.isalnum() or c in "-_" else "_" for c in args.storey)
    pgm, yml = write_ros_map(grid, args.output, name)
    rows, cols = grid.shape
    if args.json:
        emit_json({"pgm": str(pgm), "yaml": str(yml), "rows": rows, "cols": cols,
                   "resolution_m": grid.resolution_m, "origin_xy": list(grid.origin_xy)})  # fmt: skip
        return 0
    print(f"{yml}\n{pgm}\n{cols} x {rows} cells of {grid.resolution_m:g} m, origin {grid.origin_xy} m")
    return 0


def _add_map(bim_sub: argparse._SubParsersAction) -> None:
    occupancy = bim_sub.add_parser("map", help="a storey's occupancy map as ROS map_server files (PGM + YAML)")
    occupancy.add_argument("file", help="IFC file (IFC2X3 or IFC4)")
    occupancy.add_argument("--storey", required=True, help="storey name, as `insitu bim components` lists them")
    occupancy.add_argument("--resolution", type=float, default=0.05, help="cell size in metres (default 0.05)")
    occupancy.add_argument("--doors", choices=("open", "closed"), default="open")
    occupancy.add_argument("-o", "--output", required=True, help="folder for NAME.pgm and NAME.yaml")
    occupancy.add_argument("--name", help="file name without extension (default: the storey's name)")
    occupancy.add_argument("--progress", action="store_true", help="elements done / total on stderr")
    occupancy.add_argument("--json", action="store_true")
    occupancy.set_defaults(handler=_map)


def goal_line(goal: Goal) -> str:
    """One goal as ``insitu bim goals`` prints it: where the robot stands, which way it faces, the camera's
    tilt (degrees, positive looking down, as ``tilt_deg`` in the JSON) and each item's share and height."""
    x, y, yaw = goal.pose
    tilt_deg = math.degrees(goal.tilt_rad)
    way = "" if round(tilt_deg, 1) == 0 else " (looking down)" if tilt_deg > 0 else " (looking up)"
    seen = ", ".join(f"{g} ({goal.coverage[g]:.0%}, {goal.height_px[g]:.0f} px)" for g in goal.items)
    return f"({x:.2f}, {y:.2f}) m facing {math.degrees(yaw):.0f} deg, tilt {tilt_deg:.1f} deg{way}: {seen}"


def _goals(args: argparse.Namespace) -> int:
    from pathlib import Path

    from app.bim.goals import ViewingCamera, default_start, goal_points, items_to_inspect
    from app.bim.ifc import read_ifc
    from app.bim.maps import occupancy_grid
    from app.cli import emit_json

    camera = ViewingCamera.from_json(Path(args.camera).read_text())
    building = read_ifc(args.file, progress=_progress_on_stderr if args.progress else None)
    guids = [g.strip() for g in args.items.split(",") if g.strip()] if args.items else None
    storey, components = items_to_inspect(building, guids, args.storey)
    grid = occupancy_grid(building, storey)
    start = args.start if args.start else default_start(grid, camera, components)
    plan = goal_points(building, components, grid, camera, start_xy=start, storey=storey)
    if args.json:
        emit_json({"storey": storey, "start_xy": [float(v) for v in start], **plan.to_json()})
        return 0
    print(f"{len(plan.goals)} goals on {storey}, {plan.travel_m:.2f} m from ({start[0]:.2f}, {start[1]:.2f})")
    for goal in plan.goals:
        print(goal_line(goal))
    for item in plan.unreachable:
        print(f"unreachable: {item['guid']}: {item['reason']}")
    return 0


def _add_goals(bim_sub: argparse._SubParsersAction) -> None:
    goals = bim_sub.add_parser("goals", help="where the robot stands to see each item (second paper, eqs. 1-5)")
    goals.add_argument("file", help="IFC file (IFC2X3 or IFC4)")
    goals.add_argument("--items", help="comma-separated component GUIDs (default: every component of the storey)")
    goals.add_argument("--camera", required=True, help="camera JSON (K, dist, width, height; optional height_m, ...)")
    goals.add_argument("--storey", help="storey name (default: the items' storey)")
    goals.add_argument("--start", nargs=2, type=float, metavar=("X", "Y"), help="robot start, building frame (m)")
    goals.add_argument("--progress", action="store_true", help="elements done / total on stderr")
    goals.add_argument("--json", action="store_true")
    goals.set_defaults(handler=_goals)


def register(sub: argparse._SubParsersAction) -> None:
    bim = sub.add_parser("bim", help="IFC models: components to inspect")
    bim_sub = bim.add_subparsers(dest="bim_command", required=True, metavar="COMMAND")
    _add_components(bim_sub)
    _add_map(bim_sub)
    _add_goals(bim_sub)
