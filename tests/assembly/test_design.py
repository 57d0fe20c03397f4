"""Reading and checking wall designs: every problem points at its field."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geomdl import NURBS

from app.assembly.design import parse_design
from app.assembly.layout import lay_out
from app.core.problems import InputError

from .walls import arc_wall


def problems_of(raw) -> list[tuple[tuple, str]]:
    with pytest.raises(InputError) as exc:
        lay_out(parse_design(raw))
    return [(p.loc, p.msg) for p in exc.value.problems]


def locs(raw) -> list[tuple]:
    return [loc for loc, _ in problems_of(raw)]


def test_paper_wall_reads_with_its_staging(paper_wall):
    design = parse_design(paper_wall)
    assert design.frame == "building" and design.gap_m == 0.005
    assert (design.block.length_m, design.block.depth_m, design.block.height_m) == (0.17, 0.07, 0.02)
    assert design.surface.control_points_m.shape == (3, 2, 3)
    assert [s.frame for s in design.staging[:2]] == ["block100", "block101"]
    assert design.staging[0].position_m == (0.6, -1.0, 0.02)


def test_surface_evaluation_matches_geomdl(paper_wall):
    raw = paper_wall["surface"]
    design = parse_design(paper_wall)
    reference = NURBS.Surface()
    reference.degree_u, reference.degree_v = raw["degree_u"], raw["degree_v"]
    reference.ctrlpts_size_u, reference.ctrlpts_size_v = 3, 2
    reference.ctrlpts = [p for row in raw["control_points_m"] for p in row]
    reference.weights = [w for row in raw["weights"] for w in row]
    reference.knotvector_u, reference.knotvector_v = raw["knots_u"], raw["knots_v"]
    params = [(u, v) for u in np.linspace(0, 1, 7) for v in (0.0, 0.3, 1.0)]
    expected = np.array(reference.evaluate_list(params))
    got = design.surface.evaluate(np.array([p[0] for p in params]), np.array([p[1] for p in params]))
    np.testing.assert_allclose(got, expected, atol=1e-12)
    # And it is the arc it claims to be: every point 2 m from the z axis.
    np.testing.assert_allclose(np.hypot(got[:, 0], got[:, 1]), 2.0, atol=1e-12)


def test_knots_that_do_not_fit_the_control_points(paper_wall):
    paper_wall["surface"]["knots_u"] = [0, 0, 0, 0.5, 1, 1, 1]
    ((loc, msg),) = problems_of(paper_wall)
    assert loc == ("surface", "knots_u") and "needs 6 knots" in msg


def test_unclamped_and_decreasing_knots(paper_wall):
    paper_wall["surface"]["knots_u"] = [0, 0, 0.2, 1, 1, 1]
    paper_wall["surface"]["knots_v"] = [0, 1, 0.5, 1]
    assert set(locs(paper_wall)) == {("surface", "knots_u"), ("surface", "knots_v")}


def test_non_finite_numbers_point_at_their_index(paper_wall):
    paper_wall["surface"]["control_points_m"][1][0][2] = math.nan
    paper_wall["gap_m"] = math.inf
    paper_wall["block"]["height_m"] = -0.02
    assert set(locs(paper_wall)) == {
        ("surface", "control_points_m", 1, 0, 2),
        ("gap_m",),
        ("block", "height_m"),
    }


def test_weights_of_the_wrong_shape(paper_wall):
    paper_wall["surface"]["weights"] = [[1.0, 1.0], [0.9]]
    assert locs(paper_wall) == [("surface", "weights")]


def test_a_surface_lower_than_one_course(paper_wall):
    for row in paper_wall["surface"]["control_points_m"]:
        row[1][2] = 0.015  # 15 mm tall, the block is 20 mm
    ((loc, msg),) = problems_of(paper_wall)
    assert loc == ("surface", "control_points_m") and "lower than one course" in msg


def test_a_guide_wall_lower_than_one_course_points_at_height():
    assert locs(arc_wall(2.0, 40, height_m=0.01)) == [("height_m",)]


def test_a_block_longer_than_the_wall(paper_wall):
    paper_wall["block"]["length_m"] = 1.6
    ((loc, msg),) = problems_of(paper_wall)
    assert loc == ("block", "length_m") and "longer than the wall" in msg


def test_a_surface_that_falls_along_v(paper_wall):
    for row in paper_wall["surface"]["control_points_m"]:
        row[0][2], row[1][2] = 0.06, 0.0
    assert locs(paper_wall) == [("surface", "control_points_m")]


def test_surface_and_guide_are_exclusive(paper_wall):
    paper_wall["guide"] = arc_wall(2.0, 40)["guide"]
    assert locs(paper_wall) == [("surface",)]
    assert locs({"name": "nothing"}) == [("surface",)]


def test_guide_kinds_and_their_fields():
    assert locs({"name": "w", "guide": {"kind": "spiral"}, "height_m": 0.1}) == [("guide", "kind")]
    assert locs({"name": "w", "guide": {"kind": ["arc"]}, "height_m": 0.1}) == [("guide", "kind")]
    bad_arc = arc_wall(-1.0, 40)
    assert locs(bad_arc) == [("guide", "radius_m")]
    polyline = {"name": "w", "guide": {"kind": "polyline", "points_m": [[0, 0], [0, 0], [1, 0]]}, "height_m": 0.1}
    assert locs(polyline) == [("guide", "points_m")]


def test_staging_marker_ids_must_be_distinct(paper_wall):
    paper_wall["staging"]["blocks"][3]["marker_id"] = 100
    assert locs(paper_wall) == [("staging", "blocks", 3, "marker_id")]


def test_a_nurbs_guide_equals_the_same_arc_given_as_an_arc(paper_wall):
    surface = paper_wall["surface"]
    nurbs_guide = {
        "name": "nurbs guide",
        "gap_m": 0.005,
        "guide": {
            "kind": "nurbs",
            "degree": 2,
            "control_points_m": [row[0][:2] for row in surface["control_points_m"]],
            "weights": [row[0] for row in surface["weights"]],
            "knots": surface["knots_u"],
        },
        "height_m": 0.06,
    }
    a, b = lay_out(parse_design(nurbs_guide)), lay_out(parse_design(paper_wall))
    np.testing.assert_allclose(a.centres_m, b.centres_m, atol=1e-9)


def test_a_wall_too_big_to_lay_out_is_refused_before_any_work():
    huge = {"name": "w", "guide": {"kind": "polyline", "points_m": [[0, 0], [5000, 0]]}, "height_m": 10.0}
    ((loc, msg),) = problems_of(huge)
    assert loc == ("block",) and "up to 14705882 blocks in 500 courses" in msg


def test_misspelt_fields_are_errors_not_silent_defaults(paper_wall):
    paper_wall["gap"] = 0.01
    paper_wall["block"]["lenght_m"] = 0.2
    paper_wall["staging"]["blocks"][0]["yaw"] = 5
    assert locs(paper_wall) == [("gap",), ("block", "lenght_m"), ("staging", "blocks", 0, "yaw")]
    arc = arc_wall(2.0, 40)
    arc["guide"]["radius"] = 2.0
    assert locs(arc) == [("guide", "radius")]


def test_coordinates_beyond_a_site_are_refused_where_they_are(paper_wall):
    """A control point 1e308 m out (finite, but the control polygon's length overflows to infinity)."""
    paper_wall["surface"]["control_points_m"][1][1][0] = 1e308
    assert locs(paper_wall) == [("surface", "control_points_m", 1, 1, 0)]
