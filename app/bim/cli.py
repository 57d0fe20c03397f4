"""BIM commands: ``insitu bim components FILE.ifc`` lists what an IFC model holds to inspect.

Each sub-command of ``insitu bim`` has its own ``_add_<name>(bim_sub)`` below, called from ``register``.
"""

from __future__ import annotations

import argparse
import sys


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
    for warning in building.warnings:
        print(f"warning: {warning['guid']} {warning['ifc_class']}: {warning['message']}", file=sys.stderr)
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


def register(sub: argparse._SubParsersAction) -> None:
    bim = sub.add_parser("bim", help="IFC models: components to inspect")
    bim_sub = bim.add_subparsers(dest="bim_command", required=True, metavar="COMMAND")
    _add_components(bim_sub)
