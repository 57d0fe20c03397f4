"""From design JSON to the JSON the API and CLI answer with: layout report, plan text, plan-check report.

The steps in one place, so the ``insitu design ...`` commands and the ``/api/v1/designs`` routes give the
same answers: read and check the design, lay it out, check collisions and support, and refuse to plan a
wall with collisions unless the caller asks (``allow_collisions``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.assembly.collisions import WallCheck, check_layout
from app.assembly.design import PAPER_BLOCK_SIZE, StagedBlock, WallDesign, parse_design, parse_staging
from app.assembly.layout import Layout, lay_out
from app.assembly.plan_check import PlanCheckReport, check_plan
from app.assembly.plan_format import Plan, emit
from app.assembly.sequence import APPROACH_M, generate_plan
from app.core.problems import ConflictError, InputError
from app.geometry.transforms import T_from_xyzabc


@dataclass(frozen=True)
class Wall:
    """A checked design, its layout and the layout's collisions and support."""

    design: WallDesign
    layout: Layout
    check: WallCheck


class CollisionsFound(ConflictError):
    """Planning was refused: the layout has colliding blocks (``collisions``: [{"a", "b", "depth_m"}])."""

    def __init__(self, collisions: list[dict[str, Any]]) -> None:
        self.collisions = collisions
        pairs = ", ".join(f"{c['a']}/{c['b']}" for c in collisions[:10])
        more = f" and {len(collisions) - 10} more" if len(collisions) > 10 else ""
        super().__init__(
            f"the layout has {len(collisions)} colliding pair(s): {pairs}{more}; resolve them in the design "
            "or plan anyway with allow_collisions"
        )


def build_wall(raw: Any) -> Wall:
    """Read, check and lay out a design JSON object (``InputError`` with field paths when it is bad)."""
    design = parse_design(raw)
    layout = lay_out(design)
    return Wall(design, layout, check_layout(layout))


def collision_list(wall: Wall) -> list[dict[str, Any]]:
    names = wall.layout.names
    return [
        {"a": names[a], "b": names[b], "depth_m": round(float(d), 6)}
        for (a, b), d in zip(wall.check.collisions.tolist(), wall.check.depths_m, strict=True)
    ]


def layout_report(wall: Wall) -> dict[str, Any]:
    """``{"courses", "blocks": [{"name", "course", "position_m", "yaw_deg", "support_fraction"}],
    "collisions": [{"a", "b", "depth_m"}], "unsupported": [names]}``; positions are block centres in
    the design's frame, metres."""
    layout, names = wall.layout, wall.layout.names
    blocks = [
        {
            "name": names[i],
            "course": int(layout.course[i]),
            "position_m": [round(float(v), 6) for v in layout.centres_m[i]],
            "yaw_deg": round(math.degrees(float(layout.yaw_rad[i])), 4),
            "support_fraction": round(float(wall.check.support_fraction[i]), 4),
        }
        for i in range(len(layout))
    ]
    return {
        "courses": layout.courses,
        "blocks": blocks,
        "collisions": collision_list(wall),
        "unsupported": [names[i] for i in wall.check.unsupported.tolist()],
    }


def plan_text(wall: Wall, *, allow_collisions: bool = False, approach_m: float = APPROACH_M) -> str:
    """The building plan's text; :class:`CollisionsFound` when the layout collides and that is not allowed."""
    if len(wall.check.collisions) and not allow_collisions:
        raise CollisionsFound(collision_list(wall))
    return emit(generate_plan(wall.design, wall.layout, approach_m))


def staged_poses(staging: tuple[StagedBlock, ...]) -> dict[str, np.ndarray]:
    """``T_building_marker`` of every staged block whose position is given (marker frame, z up)."""
    return {
        s.frame: T_from_xyzabc(s.position_m, (s.yaw_deg or 0.0, 0.0, 0.0)) for s in staging if s.position_m is not None
    }


def base_pose(values: Any) -> np.ndarray:
    """``T_building_base`` from ``[x, y, z, a, b, c]`` in millimetres and degrees."""
    ok = isinstance(values, list | tuple) and len(values) == 6
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values)
    if not ok:
        raise InputError.at("Invalid base pose", "must be six finite numbers: x y z (mm) a b c (deg)", "base_pose")
    return T_from_xyzabc(np.asarray(values[:3], dtype=float) / 1000.0, values[3:])


def simulate(plan: Plan, T_building_base: np.ndarray, wall: Wall | None, staging: Any = None) -> dict[str, Any]:
    """The plan-check report of ``plan`` from the base pose. The design (``wall``), when given, supplies the
    block size, the building frame's name and the staged blocks; a staging JSON object overrides those."""
    block, frame, staged = PAPER_BLOCK_SIZE, "building", {}
    if wall is not None:
        block, frame, staged = wall.design.block, wall.design.frame, staged_poses(wall.design.staging)
    if staging is not None:
        staged = staged_poses(parse_staging(staging))
    return check_report(check_plan(plan, T_building_base, staged, building_frame=frame, block=block))


def check_report(report: PlanCheckReport) -> dict[str, Any]:
    """``{"ok", "steps_checked", "placed", "failures": [{"index", "line", "instruction", "reason", "detail"}]}``."""
    return {
        "ok": report.ok,
        "steps_checked": report.steps_checked,
        "placed": report.placed,
        "failures": [
            {"index": f.index, "line": f.line, "instruction": f.instruction, "reason": f.reason, "detail": f.detail}
            for f in report.failures
        ],
    }
