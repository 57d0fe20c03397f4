"""BIM filtering of items the BIM holds twice at one place: one object, one box, every copy judged alike."""

from __future__ import annotations

import dataclasses

import numpy as np

from app.inspection.bim_filter import filter_by_bim
from tests.inspection import wall_site
from tests.inspection.test_bim_filter import POSE, SWITCHES, _observed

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
    assert copied.reason.startswith(f"installed as {paired.guid}, one object with {paired.guid}")
    assert "the BIM's duplicates: faces at IoU 0.98" in copied.reason
    assert paired.reason.endswith(f"; one object with {copied.guid} (the BIM's duplicates: faces at IoU 0.98)")
    assert max(copied.localisation_error_m, paired.localisation_error_m) < 0.03
    # the pair's verdicts without the copy in the checklist: the box pairs with sw1 as before
    assert _judged([box], (SWITCH, BESIDE))["sw1"].status == "installed"


def test_a_box_for_each_copy_confirms_each_missing_copies_are_missing_and_doubt_is_shared():
    rng = np.random.default_rng(12)
    each = _judged([_observed(SWITCH, rng), _observed(COPY, rng)])  # a detector without NMS across them
    assert [each[g].status for g in ("sw1", "sw1-copy")] == ["installed", "installed"]
    assert all(
        "installed as" not in each[g].reason and "one object with" in each[g].reason for g in ("sw1", "sw1-copy")
    )
    none = _judged([])
    assert [none[g].status for g in ("sw1", "sw1-copy", "sw2")] == ["not_installed"] * 3
    doubtful = _judged([_observed(SWITCH, rng, confidence=0.1)])
    assert [doubtful[g].status for g in ("sw1", "sw1-copy")] == ["needs_review"] * 2
    assert all("confidence 0.10" in doubtful[g].reason for g in ("sw1", "sw1-copy"))
    assert not any(v.status == "false_detection" for v in doubtful.values())
