"""Assembly commands: ``insitu design layout|plan`` and ``insitu plan check``.

``insitu design layout DESIGN.json --json`` prints the layout report (courses, blocks, collisions,
unsupported); ``insitu design plan DESIGN.json -o PLAN.txt`` writes the building plan (refused, exit 2,
when blocks collide, unless ``--allow-collisions``); ``insitu plan check PLAN.txt [--design DESIGN.json]
[--base-pose x y z a b c]`` simulates it on the simulator's site (its base pose, marker board and camera boom;
a design without staging on the simulator's default staging area, and says so), exit 1 when a step fails.
Bad input: a message on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from app.assembly.plan_format import parse
from app.assembly.sequence import APPROACH_M
from app.assembly.wall import CollisionsFound, base_pose, build_wall, layout_report, plan_text, simulate
from app.core.problems import InputError


def _read_json(path: str) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise InputError.at(f"{path} is not JSON", f"{exc.msg} (line {exc.lineno}, column {exc.colno})") from exc


def _layout(args: argparse.Namespace) -> int:
    from app.cli import emit_json

    report = layout_report(build_wall(_read_json(args.design)))
    if args.json:
        emit_json(report)
    else:
        print(f"{len(report['blocks'])} blocks in {report['courses']} courses")
        print(f"collisions: {len(report['collisions'])}; unsupported: {', '.join(report['unsupported']) or 'none'}")
    return 0


def _plan(args: argparse.Namespace) -> int:
    wall = build_wall(_read_json(args.design))
    try:
        text = plan_text(wall, allow_collisions=args.allow_collisions, approach_m=args.approach_m)
    except CollisionsFound as exc:
        print(f"insitu: {exc}", file=sys.stderr)
        return 2
    if args.output == "-":
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
    return 0


def _check(args: argparse.Namespace) -> int:
    from app.cli import emit_json

    plan = parse(Path(args.plan).read_text())
    wall = build_wall(_read_json(args.design)) if args.design else None
    staging = _read_json(args.staging) if args.staging else None
    T_building_base = None if args.base_pose is None else base_pose(list(args.base_pose))
    report = simulate(plan, T_building_base, wall, staging)
    if args.json:
        emit_json(report)
    else:
        print(f"checked on {report['site']}")
        for f in report["failures"]:
            where = f" [{f['block']} at {' '.join(f'{v:g}' for v in f['pose_mm_deg'])}]" if f["pose_mm_deg"] else ""
            print(f"line {f['line']}: {f['instruction']}: {f['reason']}{where}: {f['detail']}")
        print(f"{report['steps_checked']} steps checked, {len(report['failures'])} failing, {report['placed']} placed")
    return 0 if report["ok"] else 1


def register(sub: argparse._SubParsersAction) -> None:
    design = sub.add_parser("design", help="lay out a wall design and turn it into a building plan")
    design_sub = design.add_subparsers(dest="design_command", required=True, metavar="ACTION")

    layout = design_sub.add_parser("layout", help="running-bond layout, collisions and support of a design")
    layout.add_argument("design", metavar="DESIGN.json")
    layout.add_argument("--json", action="store_true", help="print the layout report as JSON")
    layout.set_defaults(handler=_layout)

    plan = design_sub.add_parser("plan", help="write the building plan of a design")
    plan.add_argument("design", metavar="DESIGN.json")
    plan.add_argument("-o", "--output", required=True, metavar="PLAN.txt", help="where to write it ('-': stdout)")
    plan.add_argument("--allow-collisions", action="store_true", help="plan even if blocks collide")
    plan.add_argument("--approach-m", type=float, default=APPROACH_M, help="approach height above picks and places")
    plan.set_defaults(handler=_plan)

    plan_cmd = sub.add_parser("plan", help="building plans")
    plan_sub = plan_cmd.add_subparsers(dest="plan_command", required=True, metavar="ACTION")
    check = plan_sub.add_parser("check", help="simulate a plan: reach and collisions of every step")
    check.add_argument("plan", metavar="PLAN.txt")
    check.add_argument(
        "--base-pose",
        nargs=6,
        type=float,
        metavar=("X", "Y", "Z", "A", "B", "C"),
        help="robot base pose in the building frame: mm and degrees (default: the simulator's site)",
    )
    check.add_argument(
        "--design",
        metavar="DESIGN.json",
        help="take block size, frame and staging from it (no staging: the simulator's default staging area)",
    )
    check.add_argument("--staging", metavar="STAGING.json", help='staged blocks: {"blocks": [{"marker_id", ...}]}')
    check.add_argument("--json", action="store_true", help="print the report as JSON")
    check.set_defaults(handler=_check)
