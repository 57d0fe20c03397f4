"""The ROI model's training crops: one per small item or thermostat a view shows, the item near the crop's
centre and several times smaller than it, labelled only when installed, the same for a seed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from app.bim.ifc import read_ifc
from app.detection.registry import load_registry
from sim.inspection_data import CLOSE_UP_KINDS, SAMPLE_FLAT, SyntheticViews, synthetic_site
from sim.roi_data import CAMERA_M, CONTEXT, SHIFT, WEIGHTS, crops_of, write_roi_dataset

ROI = load_registry().task("installation").roi_model
assert ROI is not None


@pytest.fixture(scope="module")
def views() -> SyntheticViews:
    site = synthetic_site(read_ifc(SAMPLE_FLAT, threads=1), "Flat")
    aimed = {"close_up_share": 0.8, "close_up_weights": WEIGHTS, "close_up_camera_m": CAMERA_M}
    return SyntheticViews(site, ROI.classes, 5, **aimed)


def test_each_small_item_shown_gets_a_crop_labelled_when_installed(views: SyntheticViews) -> None:
    size = ROI.image_size_px
    crops = installed = 0
    for index in range(12):
        view = views.view(index)
        shown = [v for v in view.views if v.kind in CLOSE_UP_KINDS and v.visible_share >= 0.6]
        found = crops_of(view, ROI.classes, size, np.random.default_rng(index))
        assert len(found) <= len(shown)
        for image, labels in found:
            assert image.shape == (size, size, 3)
            for class_id, (u0, v0, u1, v1) in labels:
                assert ROI.classes[class_id] in ("switch", "outlet", "board") and 0 <= u0 < u1 <= size
                assert 0 <= v0 < v1 <= size
            # The item the crop is around: within the shift of the centre, 1/6 to 1/2.5 of the side (the larger
            # of its sides); an installed one is labelled there.
            central = [
                (c, b)
                for c, b in labels
                if abs((b[0] + b[2]) / 2 - size / 2) <= (SHIFT + 0.02) * size
                and size / CONTEXT[1] - 2 <= max(b[2] - b[0], b[3] - b[1]) <= size / CONTEXT[0] + 2
            ]
            installed += bool(central)
        crops += len(found)
    assert crops >= 10 and 0 < installed < crops  # bare boxes and thermostats are crops without their label


def test_a_dataset_of_crops_is_the_same_for_a_seed(tmp_path: Path) -> None:
    first = write_roi_dataset(tmp_path / "a", ROI.classes, 4, ROI.image_size_px, seed=9)
    write_roi_dataset(tmp_path / "b", ROI.classes, 4, ROI.image_size_px, seed=9)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert [f for f in files if f.suffix == ".jpg"]
    differing = [f for f in files if (tmp_path / "a" / f).read_bytes() != (tmp_path / "b" / f).read_bytes()]
    assert differing == [Path("data.yaml")]
    config = yaml.safe_load(first.read_text())
    assert config["names"] == dict(enumerate(ROI.classes)) and config["source"]["size_px"] == 224
