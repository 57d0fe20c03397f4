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
from app.core.problems import InputError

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
