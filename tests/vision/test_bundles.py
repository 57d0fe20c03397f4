"""Tag bundles: the shipped layouts of the paper's markers and rig, the JSON format and its errors."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.problems import InputError
from app.vision.bundles import BUNDLE_DIR, TagBundle, block_marker, building_marker, calibration_rig, tag_grid


@pytest.mark.parametrize(
    "bundle",
    [
        building_marker(),
        block_marker("block0", (100, 101)),
        calibration_rig(),
        tag_grid("tag-board", 5, 7, 0.05, 0.07, 300),
    ],
    ids=lambda b: b.name,
)
def test_shipped_json_is_the_layout(bundle: TagBundle) -> None:
    shipped = TagBundle.load(BUNDLE_DIR / f"{bundle.name}.json")
    assert [t.id for t in shipped.tags] == [t.id for t in bundle.tags]
    for a, b in zip(shipped.tags, bundle.tags, strict=True):
        assert a.size_m == b.size_m
        np.testing.assert_allclose(a.T_bundle_tag, b.T_bundle_tag, atol=1e-11)


def test_paper_layouts() -> None:
    marker = building_marker()
    assert [t.size_m for t in marker.tags] == [0.276] * 4 and marker.is_planar
    block = block_marker("block7", (120, 121))
    assert [t.size_m for t in block.tags] == [0.056, 0.056]
    corners = np.vstack([t.corners_bundle() for t in block.tags])
    assert np.all(np.abs(corners[:, 0]) <= 0.085) and np.all(np.abs(corners[:, 1]) <= 0.035)  # on the top face
    rig = calibration_rig()
    assert len(rig.tags) == 18 and not rig.is_planar
    normals = {tuple(np.round(t.T_bundle_tag[:3, 2], 6)) for t in rig.tags}
    assert len(normals) == 2
    a, b = (np.array(n) for n in normals)
    assert abs(a @ b) < 1e-9  # the two planes meet at 90 degrees


def test_round_trip() -> None:
    rig = calibration_rig()
    again = TagBundle.from_json(rig.to_json())
    assert again.name == rig.name and len(again.tags) == 18


@pytest.mark.parametrize(
    ("tags", "loc"),
    [
        ([{"id": 1, "size_m": 0.1, "T_bundle_tag": np.eye(4).tolist()}] * 2, ["tags", 1, "id"]),
        ([{"id": 900, "size_m": 0.1, "T_bundle_tag": np.eye(4).tolist()}], ["tags", 0, "id"]),
        ([{"id": 1, "size_m": -0.1, "T_bundle_tag": np.eye(4).tolist()}], ["tags", 0, "size_m"]),
        ([{"id": 1, "size_m": 0.1, "T_bundle_tag": (2 * np.eye(4)).tolist()}], ["tags", 0, "T_bundle_tag"]),
        ([], ["tags"]),
    ],
)
def test_bad_bundle_json_says_where(tags: list, loc: list) -> None:
    with pytest.raises(InputError) as info:
        TagBundle.from_json({"name": "m", "family": "tag36h11", "tags": tags})
    assert [p.as_dict()["loc"] for p in info.value.problems] == [loc]
