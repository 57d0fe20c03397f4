"""Robustness: any JSON in any member of a design, and any plan text, gives a result or an InputError."""

from __future__ import annotations

import copy
import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.assembly.design import parse_design
from app.assembly.layout import lay_out
from app.assembly.plan_format import emit, parse
from app.assembly.wall import base_pose, build_wall, simulate
from app.core.problems import InputError

from .conftest import EXAMPLE

PAPER = json.loads(EXAMPLE.read_text())

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats(allow_nan=True) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=8,
)


def member_paths(value, path=()):
    """Every path into the design (dict keys and list indices), the root excluded."""
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, child in items:
        yield (*path, key)
        yield from member_paths(child, (*path, key))


PATHS = list(member_paths(PAPER))


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.sampled_from(PATHS), json_values)
def test_replacing_any_member_never_crashes(path, value):
    design = copy.deepcopy(PAPER)
    target = design
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    try:
        layout = lay_out(parse_design(design))
    except InputError as exc:
        assert exc.problems and all(p.msg for p in exc.problems)
    else:
        assert layout.courses >= 1 and len(layout) > 0


plan_tokens = st.sampled_from(
    [
        "Gripper",
        "Goto",
        "Shift",
        "goto",
        "building",
        "block3",
        "0",
        "1",
        "-12.5",
        "1e3",
        "nan",
        "inf",
        "#",
        "x",
        " ",
        "\t",
        "\r",
        "\n",
        "\n",
        "\n",
    ]
)


@settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(plan_tokens, max_size=40).map(" ".join) | st.text(max_size=80))
def test_any_text_parses_or_fails_with_line_and_column(text):
    try:
        plan = parse(text)
    except InputError as exc:
        assert exc.problems and all(p.line >= 1 and p.column >= 1 for p in exc.problems)
    else:
        canonical = emit(plan)
        assert len(parse(canonical).steps) == len(plan.steps)
        assert emit(parse(canonical)) == canonical


coordinate = st.floats(-3000, 3000, allow_nan=False)
angle = st.floats(-360, 360, allow_nan=False)
pose = st.tuples(coordinate, coordinate, coordinate, angle, angle, angle)
instruction = st.one_of(
    st.booleans().map(lambda closed: f"Gripper {int(closed)}"),
    st.tuples(st.sampled_from(["building", "block100", "block101", "nowhere"]), pose).map(
        lambda fp: "Goto " + fp[0] + " " + " ".join(f"{v:.2f}" for v in fp[1])
    ),
    pose.map(lambda p: "Shift " + " ".join(f"{v:.2f}" for v in p)),
)


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(instruction, min_size=1, max_size=12), pose)
def test_any_plan_is_simulated_step_by_step(lines, base):
    wall = build_wall(PAPER)
    plan = parse("".join(line + "\n" for line in lines))
    report = simulate(plan, base_pose(list(base)), wall)
    assert report["steps_checked"] == len(lines)
    assert all(0 <= f["index"] < len(lines) and f["line"] == f["index"] + 1 for f in report["failures"])
    assert report["ok"] == (not report["failures"])
