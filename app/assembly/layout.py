"""Running-bond layout: blocks laid by arc length along each course's section curve.

Course ``k`` (0 at the bottom) has its block centres at height ``z_bottom + (k + 1/2) h``. Along the
course's section curve, blocks of length ``l`` with head joints ``g`` are laid at a pitch ``p = l + g``
from the wall's start (u = 0): even courses start flush, odd courses half a pitch in (the running bond's
half-block offset). Only whole blocks that fit before the wall's end are laid. A block's pose, in the
design's building frame: centre on the section curve, yaw along the curve's tangent there, level.
Nothing is moved to resolve collisions: :mod:`app.assembly.collisions` reports them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from app.assembly.design import TITLE, WallDesign
from app.assembly.surface import SectionSolver, points_near, sample_count
from app.core.problems import InputError
from app.geometry.obb import OrientedBoxes
from app.geometry.transforms import make_T

# Step, in metres of arc, to either side of a centre for its tangent.
_TANGENT_STEP_M = 1e-4
# Largest wall laid out (blocks, and section samples over all courses): bounds time and memory.
MAX_BLOCKS = 100_000
MAX_SECTION_SAMPLES = 20_000_000


@dataclass(frozen=True)
class Layout:
    """Every block of a wall, in laying order within each course (bottom course first).

    Arrays have one row per block: ``course`` (N,), ``arc_m`` (N,) the centre's arc position along its
    section, ``centres_m`` (N, 3) and ``yaw_rad`` (N,) in the building frame; ``courses`` is the count.
    """

    courses: int
    course: np.ndarray
    arc_m: np.ndarray
    centres_m: np.ndarray
    yaw_rad: np.ndarray
    half_extents_m: np.ndarray  # (3,): half the block's length, depth, height
    course_lengths_m: np.ndarray  # (courses,): length of each course's section curve

    def __len__(self) -> int:
        return len(self.course)

    @cached_property
    def names(self) -> list[str]:
        """``c<course>b<index in course>``, e.g. ``c1b4``."""
        starts = np.searchsorted(self.course, np.arange(self.courses))
        return [f"c{c}b{i - starts[c]}" for i, c in enumerate(self.course.tolist())]

    def rotations(self) -> np.ndarray:
        """(N, 3, 3) block rotations: x along the block's length, z up."""
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        R = np.zeros((len(self), 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
        return R

    def boxes(self) -> OrientedBoxes:
        return OrientedBoxes(self.centres_m, self.rotations(), np.tile(self.half_extents_m, (len(self), 1)))

    def T_building_block(self, i: int) -> np.ndarray:
        """Pose of block ``i``'s centre frame (x along its length, z up) in the building frame."""
        c, s = np.cos(self.yaw_rad[i]), np.sin(self.yaw_rad[i])  # as rotations() does, for one block
        return make_T(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), self.centres_m[i])


def course_arc_positions(length_m: float, course: int, block_length_m: float, gap_m: float) -> np.ndarray:
    """Arc positions of the block centres of one course of a running bond on a section ``length_m`` long."""
    pitch = block_length_m + gap_m
    start = 0.0 if course % 2 == 0 else pitch / 2
    room = length_m - start - block_length_m
    if room < -1e-9:
        return np.zeros(0)
    count = math.floor(room / pitch + 1e-9) + 1
    return start + block_length_m / 2 + pitch * np.arange(count)


def lay_out(design: WallDesign) -> Layout:
    """The running-bond layout of a checked design (see :func:`app.assembly.design.parse_design`)."""
    surface, block = design.surface, design.block
    n_samples = sample_count(surface, block.length_m)
    # The surface lies within its control points' hull: bound the work before doing it.
    z = surface.control_points_m[:, :, 2]
    courses_at_most = math.floor((z.max() - z.min()) / block.height_m + 1e-9)
    estimate = courses_at_most * surface.control_polygon_length_m() / (block.length_m + design.gap_m)
    if estimate > MAX_BLOCKS or courses_at_most * n_samples > MAX_SECTION_SAMPLES:
        msg = f"the wall would take up to {estimate:.0f} blocks in {courses_at_most} courses"
        msg += f"; at most {MAX_BLOCKS} are laid out"
        raise InputError.at(TITLE, msg, "block")
    solver = SectionSolver(surface, np.linspace(*surface.u_range, n_samples))
    if not solver.rises_with_v():
        raise InputError.at(TITLE, "the surface must rise along v (v runs up the wall)", "surface", "control_points_m")
    z_bottom, z_top = solver.bottom_top_m()
    courses = math.floor((z_top - z_bottom) / block.height_m + 1e-9)
    if courses < 1:
        where = ("height_m",) if design.from_guide else ("surface", "control_points_m")
        msg = f"the wall is {max(z_top - z_bottom, 0.0):.4f} m high, lower than one course ({block.height_m} m)"
        raise InputError.at(TITLE, msg, *where)
    heights = z_bottom + (np.arange(courses) + 0.5) * block.height_m
    sections = solver.sections(heights)
    lengths = sections.arc_length_m[:, -1]
    if lengths.min() < block.length_m:
        msg = f"the block ({block.length_m} m) is longer than the wall ({lengths.min():.4f} m)"
        raise InputError.at(TITLE, msg, "block", "length_m")

    course_ids, arcs, sample_u, sample_v = [], [], [], []
    for k in range(courses):
        arc = course_arc_positions(float(lengths[k]), k, block.length_m, design.gap_m)
        around = np.stack([arc - _TANGENT_STEP_M, arc, arc + _TANGENT_STEP_M], axis=1)
        sample_u.append(np.interp(around, sections.arc_length_m[k], sections.u))
        sample_v.append(np.interp(around, sections.arc_length_m[k], sections.v[k]))
        course_ids.append(np.full(len(arc), k))
        arcs.append(arc)
    course = np.concatenate(course_ids).astype(int)
    arc_m = np.concatenate(arcs)
    u3, v3 = np.concatenate(sample_u).reshape(-1), np.concatenate(sample_v).reshape(-1)

    # Exact points on the surface at those u and the course height: centre and its two tangent neighbours.
    points = points_near(surface, u3, np.repeat(heights[course], 3), v3).reshape(-1, 3, 3)
    tangent = points[:, 2] - points[:, 0]
    return Layout(
        courses=courses,
        course=course,
        arc_m=arc_m,
        centres_m=points[:, 1],
        yaw_rad=np.arctan2(tangent[:, 1], tangent[:, 0]),
        half_extents_m=np.array([block.length_m, block.depth_m, block.height_m]) / 2,
        course_lengths_m=lengths,
    )
