"""Assembly sequence and the building plan it becomes (the first paper, section 3.3.2).

Blocks go bottom course first and along each course by arc length, so every block's supports are in
place before it. Each block takes nine instructions, the paper's pick-and-place::

    # c0b0 from block100
    Gripper 0                                    open
    Goto block100 0 0 A 0 0 0                    above the staged block, in its own marker frame
    Goto block100 0 0 -h/2 0 0 0                 down to its centre (marker frame on the top face)
    Gripper 1                                    close
    Shift 0 0 A 0 0 0                            lift
    Goto building x y z+A yaw 0 0                above the target, in the building frame
    Goto building x y z yaw 0 0                  down to place (block centre)
    Gripper 0                                    release
    Goto building x y z+A yaw 0 0                retreat

``A`` is the approach height (``approach_m``). Staged blocks are used in the order the design's staging
area lists them; without one, marker ids 0, 1, 2, ... are assumed.
"""

from __future__ import annotations

import math

import numpy as np

from app.assembly.design import TITLE, StagedBlock, WallDesign
from app.assembly.layout import Layout
from app.assembly.plan_format import Comment, Goto, Gripper, Instruction, Plan, Shift
from app.assembly.site import DEFAULT_SITE, SiteGeometry, default_staging
from app.core.problems import InputError
from app.geometry.transforms import T_from_xyzabc

APPROACH_M = 0.3
_LEVEL = (0.0, 0.0, 0.0)


def assembly_sequence(layout: Layout) -> np.ndarray:
    """Block indices in building order: bottom course first, along each course by arc length."""
    return np.lexsort((layout.arc_m, layout.course))


def staged_blocks(design: WallDesign, count: int) -> tuple[StagedBlock, ...]:
    """The staged blocks the plan will use, one per wall block."""
    staging = design.staging or tuple(StagedBlock(i) for i in range(count))
    if len(staging) < count:
        raise InputError.at(
            TITLE, f"the wall needs {count} blocks, the staging area has {len(staging)}", "staging", "blocks"
        )
    return staging[:count]


def staged_poses(
    design: WallDesign, layout: Layout, approach_m: float = APPROACH_M, site: SiteGeometry = DEFAULT_SITE
) -> list[tuple[StagedBlock, np.ndarray]]:
    """The staged blocks the plan uses with their ``T_building_marker`` (marker frame on the top face, z
    up): where the design puts them, the others on the site's default staging area
    (:func:`app.assembly.site.default_staging`, refused when it has no room for them)."""
    staging = staged_blocks(design, len(layout))
    unplaced = [s for s in staging if s.position_m is None]
    slots = iter(default_staging(len(unplaced), design.block, (layout.names, layout.boxes()), approach_m, site))
    return [
        (s, next(slots) if s.position_m is None else T_from_xyzabc(s.position_m, (s.yaw_deg or 0.0, 0.0, 0.0)))
        for s in staging
    ]


def generate_plan(design: WallDesign, layout: Layout, approach_m: float = APPROACH_M) -> Plan:
    """The building plan for a laid-out design (see the module doc for the steps of one block)."""
    if not (math.isfinite(approach_m) and approach_m > 0):
        raise InputError.at(TITLE, "must be a positive number of metres", "approach_m")
    order = assembly_sequence(layout)
    staging = staged_blocks(design, len(order))
    names = layout.names
    up_mm = approach_m * 1000
    grasp_mm = -design.block.height_m / 2 * 1000
    entries: list[Comment | Instruction] = []
    for block_index, staged in zip(order.tolist(), staging, strict=True):
        x, y, z = (float(v) * 1000 for v in layout.centres_m[block_index])
        yaw = math.degrees(float(layout.yaw_rad[block_index]))
        above = Goto(design.frame, (x, y, z + up_mm), (yaw, 0.0, 0.0))
        entries += [
            Comment(f"{names[block_index]} from {staged.frame}"),
            Gripper(False),
            Goto(staged.frame, (0.0, 0.0, up_mm), _LEVEL),
            Goto(staged.frame, (0.0, 0.0, grasp_mm), _LEVEL),
            Gripper(True),
            Shift((0.0, 0.0, up_mm), _LEVEL),
            above,
            Goto(design.frame, (x, y, z), (yaw, 0.0, 0.0)),
            Gripper(False),
            above,
        ]
    return Plan(tuple(entries))
