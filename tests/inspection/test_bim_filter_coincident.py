"""BIM filtering of items the BIM holds twice at one place: one object, one box, every copy judged alike."""

from __future__ import annotations

import dataclasses

import numpy as np

from app.inspection.bim_filter import face_recess_m, filter_by_bim, stacks
from tests.inspection import wall_site
from tests.inspection.test_bim_filter import POSE, SWITCHES, _box_around, _casement_stack, _fan_to, _observed

CAMERA, T = wall_site.CAMERA, wall_site.T_building_camera(POSE)
SWITCH, BESIDE = SWITCHES[0], SWITCHES[1]
COPY = dataclasses.replace(SWITCH, guid="sw1-copy", width_m=0.088)  # another family, 2 mm wider: IoU 0.98


def _judged(boxes, items=(SWITCH, COPY, BESIDE)):
    return {v.guid: v for v in filter_by_bim(boxes, list(items), CAMERA, T)}


def test_one_box_confirms_the_switch_and_its_copy_and_names_the_duplicate():
    rng = np.random.default_rng(11)
    box = _observed(SWITCH, rng)
    judged = _judged([box])
    assert {g: v.status for g, v in judged.items()} == {
        "sw1": "installed",
        "sw1-copy": "installed",
        "sw2": "not_installed",  # beside them, not coincident: no box, a good view
    }
    paired, copied = sorted([judged["sw1"], judged["sw1-copy"]], key=lambda v: "installed as" in v.reason)
    assert copied.box_px == paired.box_px == box.box_px and copied.confidence == paired.confidence == 0.9
    assert copied.position_building_m == paired.position_building_m
    assert copied.reason.startswith(
        f"the BIM holds it again at its place as {paired.guid} (faces at IoU 0.98); installed as {paired.guid}:"
        " switch at IoU"
    )
    assert paired.reason.endswith(f"; the BIM holds it again at its place as {copied.guid} (faces at IoU 0.98)")
    assert max(copied.localisation_error_m, paired.localisation_error_m) < 0.03
    # the pair's verdicts without the copy in the checklist: the box pairs with sw1 as before
    assert _judged([box], (SWITCH, BESIDE))["sw1"].status == "installed"


def test_a_box_for_each_copy_confirms_each_missing_copies_are_missing_and_doubt_is_shared():
    rng = np.random.default_rng(12)
    each = _judged([_observed(SWITCH, rng), _observed(COPY, rng)])  # a detector without NMS across them
    assert [each[g].status for g in ("sw1", "sw1-copy")] == ["installed", "installed"]
    assert all("installed as" not in each[g].reason and "holds it again" in each[g].reason for g in ("sw1", "sw1-copy"))
    none = _judged([])
    assert [none[g].status for g in ("sw1", "sw1-copy", "sw2")] == ["not_installed"] * 3
    doubtful = _judged([_observed(SWITCH, rng, confidence=0.1)])
    assert [doubtful[g].status for g in ("sw1", "sw1-copy")] == ["needs_review"] * 2
    assert all("confidence 0.10" in doubtful[g].reason for g in ("sw1", "sw1-copy"))
    assert not any(v.status == "false_detection" for v in doubtful.values())


def test_a_casement_listed_twice_in_a_stack_is_one_member_of_the_run():
    """Three casements one above another, the middle one in the BIM twice: a box around the three fits the
    run's rectangle (IoU 0.99) and confirms all four items, each placed within 1 cm; without its copies
    counted once the column split into (lower, middle) and (copy, upper), and that box, matched to the pair
    at IoU 0.65, placed them 36 cm off and left the upper one not_installed."""
    pose, T_stack, (lower, middle, upper), wall = _casement_stack()
    copy = dataclasses.replace(middle, guid="middle-copy")
    fan = _fan_to(wall_site.WALL_X_M + 0.18, pose)
    items = [lower, middle, copy, upper]
    recess = {c.guid: face_recess_m(c, wall) for c in items}
    runs = {tuple(m.guid for m in s.members) for s in stacks(items, items)}
    assert ("lower", "middle", "upper") in runs and ("lower", "middle-copy", "upper") in runs
    assert not any({"middle", "middle-copy"} <= set(run) for run in runs)
    box = _box_around([lower, middle, upper], pose, T_stack, wall, fan)
    judged = filter_by_bim([box], items, CAMERA, T_stack, recess_m=recess, fan=fan, neighbours=items)
    assert [v.status for v in judged] == ["installed"] * 4
    assert max(v.localisation_error_m for v in judged) < 0.01
    assert "run of 3 windows" in judged[1].reason and "run of 3 windows" in judged[2].reason
