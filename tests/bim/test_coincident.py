"""Coincident components: the BIM holding one object twice at one place, against items that merely abut."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import ifcopenshell
import ifcopenshell.guid
import ifcopenshell.util.element
import numpy as np
import pytest

from app.bim.building import Component
from app.bim.coincident import COINCIDENT_IOU, coincident_groups, face_iou
from app.bim.ifc import SHARED_IFC_DIR, read_ifc
from app.bim.sample_flat import write_sample_flat
from app.bim.visibility import face_of
from tests.bim.imported import imported
from tests.conftest import shared_data

WINDOW = Component(
    "window", "IfcWindow", "window", "Level 1", np.array([2.0, 0.15, 0.9]), 0.82, 0.76, 0.3, np.array([0.0, -1.0, 0.0])
)


def _moved(item: Component, guid: str, **changes) -> Component:
    offset = np.asarray(changes.pop("by", (0.0, 0.0, 0.0)), float)
    return dataclasses.replace(item, guid=guid, position=item.position + offset, **changes)


def test_a_window_pasted_twice_is_one_group_and_abutting_or_other_items_are_not():
    twice = _moved(WINDOW, "twice")
    wider = _moved(WINDOW, "wider", width_m=0.86)  # another family of one frame more: IoU 0.82 / 0.86
    reversed_ = _moved(WINDOW, "reversed", normal=-WINDOW.normal)  # an exporter's other side: the same pane
    above = _moved(WINDOW, "above", by=(0.0, 0.0, 0.83))  # the casement over it, 7 cm apart: a stack
    half = _moved(WINDOW, "half", by=(0.41, 0.0, 0.0))  # half across: IoU 1/3
    door = _moved(WINDOW, "door", ifc_class="IfcDoor")
    upstairs = _moved(WINDOW, "upstairs", storey="Level 2")
    outside = _moved(WINDOW, "outside", by=(0.0, -0.15, 0.0))  # 15 cm off its plane: another wall's
    assert face_iou(WINDOW, twice) == pytest.approx(1.0)
    assert face_iou(WINDOW, wider) == pytest.approx(0.82 / 0.86)
    assert face_iou(WINDOW, reversed_) == pytest.approx(1.0)
    assert face_iou(WINDOW, above) == 0.0 and face_iou(WINDOW, half) == pytest.approx(1 / 3)
    assert face_iou(WINDOW, door) == 0.0 and face_iou(WINDOW, outside) == 0.0
    items = [WINDOW, above, half, door, upstairs, outside, wider, twice, reversed_]
    (group,) = coincident_groups(items)
    assert group.guids == ("reversed", "twice", "wider", "window")
    assert group.iou == pytest.approx(0.82 / 0.86) and group.others("window") == ("reversed", "twice", "wider")
    (strict,) = coincident_groups(items, iou_threshold=0.99)
    assert strict.guids == ("reversed", "twice", "window") and strict.iou == pytest.approx(1.0)
    assert coincident_groups([WINDOW]) == [] and coincident_groups([]) == []


@pytest.mark.parametrize("threshold", [0.5, 0.9])
def test_the_kd_tree_finds_every_pair_a_comparison_of_all_pairs_finds(threshold: float):
    """300 pairs, 10 m apart from each other, the second of each smaller by up to half of ``1 - threshold``
    per side, moved by up to that share of each side along its wall and up and by up to 15 cm off its plane:
    grouped exactly when their faces' IoU reaches the threshold (147 and 98 of them)."""
    rng = np.random.default_rng(4)
    spread = (1.0 - threshold) / 2
    pairs = []
    for k in range(300):
        size = rng.uniform(0.1, 3.0, 2)
        a = _moved(WINDOW, f"a{k}", by=(10.0 * k, 0.0, 0.0), width_m=size[0], height_m=size[1])
        along, off, up = rng.uniform(-spread, spread), rng.uniform(-0.15, 0.15), rng.uniform(-spread, spread)
        shift = (along * size[0], off, up * size[1])
        scale = rng.uniform(1.0 - spread, 1.0, 2)
        pairs.append((a, _moved(a, f"b{k}", by=shift, width_m=size[0] * scale[0], height_m=size[1] * scale[1])))
    grouped = {g.guids for g in coincident_groups([c for pair in pairs for c in pair], iou_threshold=threshold)}
    expected = {(a.guid, b.guid) for a, b in pairs if face_iou(a, b) >= threshold}
    assert grouped == expected and len(expected) == {0.5: 147, 0.9: 98}[threshold]


def test_switches_back_to_back_on_a_partition_are_two_objects_a_switch_placed_twice_one():
    switch = Component(
        "switch", "IfcSwitchingDevice", "switch", "Level 1", np.array([1.0, -0.01, 1.05]), 0.08, 0.08, 0.02,
        np.array([0.0, -1.0, 0.0]),
    )  # fmt: skip
    behind = _moved(switch, "behind", by=(0.0, 0.12, 0.0), normal=-switch.normal)  # the partition's far side
    again = _moved(switch, "again", by=(0.002, 0.0, 0.0))  # 2 mm off: IoU 0.95
    assert face_iou(switch, behind) == 0.0
    assert face_iou(switch, again) == pytest.approx(0.078 / 0.082)
    assert [g.guids for g in coincident_groups([switch, behind, again])] == [("again", "switch")]


DUPLEX_TWINS = [  # duplex's two flats are one another's image by a half turn about (4.4, -8.9)
    ("1hOSvn6df7F8_7GcBWlSga", "1hOSvn6df7F8_7GcBWlS2V"),
    ("1hOSvn6df7F8_7GcBWlSp1", "1hOSvn6df7F8_7GcBWlS1M"),
    ("1l0GAJtRTFv8$zmKJOH4u1", "1l0GAJtRTFv8$zmKJOH4kJ"),
]


def test_duplex_holds_no_coincident_items_its_window_pairs_are_the_two_flats_twins():
    """The window pairs taken for duplicates (RESULTS, YOLO on duplex: "…Sga/…S2V, …Sp1/…S1M, …4u1/…4kJ") are
    each window and its twin in the other flat, 13-19 m away on the opposite facade; no two items of the
    model overlap at all (IoU 0 for all 703 pairs), the stacked casements included (faces 0.83 m apart)."""
    building = imported(shared_data(SHARED_IFC_DIR / "duplex.ifc", "the duplex model"))
    assert coincident_groups(building.components) == []
    assert max(face_iou(a, b) for a, b in itertools.combinations(building.components, 2)) == 0.0
    by_guid = {c.guid: c for c in building.components}
    centre = np.array([4.4, -8.9])
    for guid, twin in DUPLEX_TWINS:
        a, b = face_of(by_guid[guid], 1), face_of(by_guid[twin], 1)
        assert a.centre[:2] + b.centre[:2] == pytest.approx(2 * centre, abs=1e-3)
        assert a.centre[2] == pytest.approx(b.centre[2]) and a.normal @ b.normal == pytest.approx(-1.0)
        assert np.linalg.norm(a.centre - b.centre) > 13.0 and face_iou(by_guid[guid], by_guid[twin]) == 0.0
    assert COINCIDENT_IOU == 0.9


def test_the_import_warns_of_a_window_pasted_twice(tmp_path: Path):
    """The sample flat with one window copied in place (its placement and body deep-copied, a new GUID, in
    the same storey): both are imported, one warning each naming the other; the flat itself has none."""
    write_sample_flat(tmp_path / "flat.ifc")
    model = ifcopenshell.open(str(tmp_path / "flat.ifc"))
    window = model.by_type("IfcWindow")[0]
    copy = ifcopenshell.util.element.copy_deep(model, window)
    copy.GlobalId = ifcopenshell.guid.new()
    for rel in window.ContainedInStructure:
        rel.RelatedElements = [*rel.RelatedElements, copy]
    model.write(str(tmp_path / "pasted-twice.ifc"))
    assert read_ifc(tmp_path / "flat.ifc").warnings == []
    building = read_ifc(tmp_path / "pasted-twice.ifc")
    assert len(building.components) == 15  # the flat's 14 and the copy
    pair = sorted([window.GlobalId, copy.GlobalId])
    assert [(w["guid"], w["ifc_class"]) for w in building.warnings] == [(g, "IfcWindow") for g in pair]
    for warning, other in zip(building.warnings, reversed(pair), strict=True):
        assert warning["message"].startswith(f"at one place with {other} (faces at IoU 1.00): the BIM holds one")
