"""Running-bond layout, collisions and support, against walls whose answers are known by hand."""

from __future__ import annotations

import itertools
import math

import numpy as np

from app.assembly.collisions import check_layout
from app.assembly.design import parse_design
from app.assembly.layout import course_arc_positions, lay_out

from .walls import arc_wall


def test_paper_wall_courses_counts_and_half_block_offsets(paper_wall):
    layout = lay_out(parse_design(paper_wall))
    assert layout.courses == 3
    # 1.5 m of arc, pitch 0.175 m: flush courses fit 8 blocks (7 pitches + 0.17 = 1.395 m), offset courses
    # start 87.5 mm in and also fit 8 (ending at 1.4825 m).
    assert np.bincount(layout.course).tolist() == [8, 8, 8]
    np.testing.assert_allclose(layout.course_lengths_m, 1.5, atol=5e-6)
    first = [layout.arc_m[layout.course == k][0] for k in range(3)]
    np.testing.assert_allclose(first, [0.085, 0.085 + 0.0875, 0.085], atol=1e-12)
    np.testing.assert_allclose(np.diff(layout.arc_m[layout.course == 1]), 0.175, atol=1e-12)
    assert layout.names[:2] == ["c0b0", "c0b1"] and layout.names[8] == "c1b0"


def test_paper_wall_block_poses_lie_on_the_arc_and_follow_its_tangent(paper_wall):
    layout = lay_out(parse_design(paper_wall))
    np.testing.assert_allclose(np.hypot(layout.centres_m[:, 0], layout.centres_m[:, 1]), 2.0, atol=1e-9)
    np.testing.assert_allclose(layout.centres_m[:, 2], 0.01 + 0.02 * layout.course, atol=1e-12)
    # The arc starts at -0.375 rad; a centre s metres along it sits at angle -0.375 + s / 2.
    angle = np.arctan2(layout.centres_m[:, 1], layout.centres_m[:, 0])
    np.testing.assert_allclose(angle, -0.375 + layout.arc_m / 2.0, atol=5e-6)
    np.testing.assert_allclose(layout.yaw_rad, angle + math.pi / 2, atol=1e-8)  # tangent of a CCW arc


def test_paper_wall_has_no_collisions_and_flags_the_overhanging_end_blocks(paper_wall):
    layout = lay_out(parse_design(paper_wall))
    check = check_layout(layout)
    assert len(check.collisions) == 0
    # c1b7 ends 87.5 mm past course 0's last block and its centre overhangs it by 2.5 mm; c2b0 starts
    # flush above course 1's first block, which begins 87.5 mm in: its centre is 2.5 mm short of it.
    assert [layout.names[i] for i in check.unsupported] == ["c1b7", "c2b0"]
    # An inner block of course 1 rests on two blocks but for the 5 mm joint: 16 of 17 sample columns.
    np.testing.assert_allclose(check.support_fraction[layout.names.index("c1b3")], 16 / 17)
    np.testing.assert_allclose(check.support_fraction[layout.course == 0], 1.0)


def test_a_surface_curved_too_tightly_reports_every_adjacent_pair():
    # Radius 0.5 m: adjacent blocks turn by 0.175 / 0.5 rad, so their inner corners (at r = 0.465 m,
    # 85 mm out) reach past the bisecting plane: atan(0.085 / 0.465) = 0.1810 > 0.175 rad.
    layout = lay_out(parse_design(arc_wall(0.5, 120)))
    check = check_layout(layout)
    expected = []
    for k in range(layout.courses):
        idx = np.flatnonzero(layout.course == k)
        expected += [(int(a), int(b)) for a, b in itertools.pairwise(idx)]
    assert sorted(map(tuple, check.collisions.tolist())) == expected
    assert np.all(check.depths_m > 0.004)


def test_collision_threshold_radius_matches_the_corner_geometry():
    # Inner corners meet where atan(0.085 / (r - 0.035)) = 0.0875 / r: between r = 1.1 and 1.2 m.
    assert len(check_layout(lay_out(parse_design(arc_wall(1.1, 60)))).collisions) > 0
    assert len(check_layout(lay_out(parse_design(arc_wall(1.2, 60)))).collisions) == 0


def test_a_straight_dry_wall_with_no_joint_touches_but_does_not_collide():
    design = {
        "name": "straight",
        "gap_m": 0.0,
        "height_m": 0.1,
        "guide": {"kind": "polyline", "points_m": [[0, 0], [1.0, 0], [1.7, 0]]},
    }
    layout = lay_out(parse_design(design))
    assert layout.courses == 5
    assert np.bincount(layout.course).tolist() == [10, 9, 10, 9, 10]
    np.testing.assert_allclose(layout.centres_m[:10, 0], 0.085 + 0.17 * np.arange(10), atol=1e-12)
    np.testing.assert_allclose(layout.yaw_rad, 0.0, atol=1e-12)
    check = check_layout(layout)
    assert len(check.collisions) == 0
    # Offset courses end half a block short: nothing overhangs, every block is supported.
    assert len(check.unsupported) == 0


def test_section_heights_are_exact_on_a_leaning_surface_with_nonlinear_v():
    # A plane leaning out by 0.2 m per metre of height, with v spaced unevenly (degree 2 in v).
    zs = [0.0, 0.01, 0.1]
    grid = [[[0.2 * z, y, z] for z in zs] for y in (0.0, 0.5, 1.0)]
    design = {
        "name": "leaning",
        "gap_m": 0.01,
        "surface": {
            "degree_u": 1,
            "degree_v": 2,
            "control_points_m": grid,
            "knots_u": [0, 0, 0.5, 1, 1],
            "knots_v": [0, 0, 0, 1, 1, 1],
        },
    }
    layout = lay_out(parse_design(design))
    assert layout.courses == 5
    np.testing.assert_allclose(layout.centres_m[:, 2], 0.01 + 0.02 * layout.course, atol=1e-12)
    np.testing.assert_allclose(layout.centres_m[:, 0], 0.2 * layout.centres_m[:, 2], atol=1e-12)
    np.testing.assert_allclose(layout.yaw_rad, math.pi / 2, atol=1e-9)  # the wall runs along +y


def test_course_arc_positions_of_flush_and_offset_courses():
    np.testing.assert_allclose(course_arc_positions(0.53, 0, 0.17, 0.005), [0.085, 0.26, 0.435])
    np.testing.assert_allclose(course_arc_positions(0.53, 1, 0.17, 0.005), [0.1725, 0.3475])
    assert len(course_arc_positions(0.1, 0, 0.17, 0.0)) == 0
