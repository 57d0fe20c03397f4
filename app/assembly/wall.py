"""From design JSON to the JSON the API and CLI answer with: layout report, plan text, plan-check report.

The steps in one place, so the ``insitu design ...`` commands and the ``/api/v1/designs`` routes give the
same answers: read and check the design, lay it out, check collisions and support, and refuse to plan a
wall with collisions unless the caller asks (``allow_collisions``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from app.assembly.collisions import WallCheck, check_layout
from app.assembly.design import PAPER_BLOCK_SIZE, StagedBlock, WallDesign, parse_design, parse_staging
from app.assembly.layout import Layout, lay_out
from app.assembly.plan_check import PlanCheckReport, StepFailure, check_plan
from app.assembly.plan_format import Goto, Plan, emit, emit_instruction
from app.assembly.sequence import APPROACH_M, generate_plan, staged_poses
from app.assembly.site import DEFAULT_SITE, SiteGeometry, site_for_wall, staging_reasons
from app.core.problems import ConflictError, InputError
from app.geometry.transforms import T_from_xyzabc, T_to_xyzabc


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


def base_pose(values: Any) -> np.ndarray:
    """``T_building_base`` from ``[x, y, z, a, b, c]`` in millimetres and degrees."""
    ok = isinstance(values, list | tuple) and len(values) == 6
    ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values)
    if not ok:
        raise InputError.at("Invalid base pose", "must be six finite numbers: x y z (mm) a b c (deg)", "base_pose")
    return T_from_xyzabc(np.asarray(values[:3], dtype=float) / 1000.0, values[3:])


def _explicit_staging(staging: tuple[StagedBlock, ...]) -> list[tuple[StagedBlock, np.ndarray]]:
    """The staged blocks whose position is given, with ``T_building_marker`` (marker frame, z up)."""
    return [(s, T_from_xyzabc(s.position_m, (s.yaw_deg or 0.0, 0.0, 0.0))) for s in staging if s.position_m is not None]


def _staging_failures(
    plan: Plan, staged: list[tuple[StagedBlock, np.ndarray]], wall: Wall, site: SiteGeometry, approach_m: float
) -> list[StepFailure]:
    """The staged blocks the run could not use (not seen, beside the wall, out of reach), each reported
    at the plan's first step that goes to it."""
    if not staged:
        return []
    T = np.array([T for _, T in staged])
    reasons = staging_reasons(site, T, wall.design.block, (wall.layout.names, wall.layout.boxes()), approach_m)
    first = {}
    for i, step in enumerate(plan.steps):
        if isinstance(step, Goto):
            first.setdefault(step.frame, (i, step))
    out = []
    for (s, T_marker), reason in zip(staged, reasons, strict=True):
        if reason and s.frame in first:
            i, step = first[s.frame]
            xyz, abc = T_to_xyzabc(T_marker)
            pose = tuple(round(float(v), 2) for v in (*(np.asarray(xyz) * 1000.0), *abc))
            detail = f"staged {s.frame} at ({xyz[0]:.3f}, {xyz[1]:.3f}) m: {reason}"
            out.append(StepFailure(i, step.line, emit_instruction(step), "staging", detail, s.frame, pose))
    return out


def simulate(
    plan: Plan,
    T_building_base: np.ndarray | None,
    wall: Wall | None,
    staging: Any = None,
    approach_m: float = APPROACH_M,
) -> dict[str, Any]:
    """The plan-check report of ``plan`` on a site: the simulator's (:data:`app.assembly.site.DEFAULT_SITE`:
    its marker board and camera boom are obstacles, its camera must see the staged blocks), from its base
    pose unless ``T_building_base`` is given. The design (``wall``), when given, supplies the block size,
    the building frame's name and the staged blocks, those without a position on the simulator's default
    staging area; a staging JSON object replaces the design's. The report says which staging and base pose
    it used (``"site"``); staged blocks the run could not use come first among the failures. The building
    marker lies where the wall leaves it room, as in the simulator (:func:`app.assembly.site.site_for_wall`)."""
    site = DEFAULT_SITE if T_building_base is None else replace(DEFAULT_SITE, T_building_base=T_building_base)
    notes = ["base pose: " + ("given" if T_building_base is not None else "the simulator's site")]
    if wall is not None:
        try:
            site = site_for_wall(wall.layout.boxes(), site)
        except InputError as exc:  # checked where it lies: a wall over it is a collision with its board
            notes.append(f"building marker: {exc.problems[0].msg}")
    block, frame, staged = PAPER_BLOCK_SIZE, "building", []
    if staging is not None:
        staged = _explicit_staging(parse_staging(staging))
        notes.append("staging: given")
    elif wall is not None:
        staged = staged_poses(wall.design, wall.layout, approach_m, site)  # refused when there is no room
        default = len(staged) - sum(s.position_m is not None for s in wall.design.staging)
        where = f"the simulator's default staging area for {default} block(s)" if default else "the design's"
        notes.append(f"staging: {where}")
    if wall is not None:
        block, frame = wall.design.block, wall.design.frame
    report = check_plan(
        plan,
        site.T_building_base,
        {s.frame: T for s, T in staged},
        building_frame=frame,
        block=block,
        obstacles=site.obstacles(),
    )
    up_front = _staging_failures(plan, staged, wall, site, approach_m) if wall is not None else []
    return {**check_report(replace(report, failures=up_front + report.failures)), "site": "; ".join(notes)}


def check_report(report: PlanCheckReport) -> dict[str, Any]:
    """``{"ok", "steps_checked", "placed", "failures": [{"index", "line", "instruction", "reason", "detail",
    "block", "pose_mm_deg"}]}``."""
    return {
        "ok": report.ok,
        "steps_checked": report.steps_checked,
        "placed": report.placed,
        "failures": [
            {
                "index": f.index,
                "line": f.line,
                "instruction": f.instruction,
                "reason": f.reason,
                "detail": f.detail,
                "block": f.block,
                "pose_mm_deg": None if f.pose_mm_deg is None else list(f.pose_mm_deg),
            }
            for f in report.failures
        ],
    }
