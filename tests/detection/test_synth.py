"""Synthetic installation data: the same for a seed, labelled where the components really are in the image,
with the registry's class ids, and with what is not installed and the distractors left unlabelled; wall-crack
data labelled with its cracks only."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from app.bim.ifc import read_ifc
from app.core.problems import InputError
from app.detection.registry import load_registry
from sim.bim_world import bim_world, render_view
from sim.inspection_data import (
    CRACKS_PER_SITE,
    MIN_VISIBLE_DEFECT_SHARE,
    MIN_VISIBLE_SHARE,
    SAMPLE_FLAT,
    SyntheticViews,
    merge_datasets,
    synthetic_site,
    write_dataset,
    yolo_label_lines,
)

CLASSES = load_registry().task("installation").classes


@pytest.fixture(scope="module")
def views() -> SyntheticViews:
    return SyntheticViews(synthetic_site(read_ifc(SAMPLE_FLAT, threads=1), "Flat"), CLASSES, seed=3, views_per_site=4)


def test_a_dataset_is_the_same_for_a_seed_and_split_by_site(tmp_path: Path) -> None:
    first = write_dataset(tmp_path / "a", CLASSES, 5, seed=7, views_per_site=1)
    again = write_dataset(tmp_path / "b", CLASSES, 5, seed=7, views_per_site=1)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len([f for f in files if f.suffix == ".jpg"]) == 5
    differing = [f for f in files if (tmp_path / "a" / f).read_bytes() != (tmp_path / "b" / f).read_bytes()]
    assert differing == [Path("data.yaml")]  # its path: the folder's own
    # Site 4 of 0-4 is val (every fifth site); the data.yaml is what Ultralytics reads, names the registry's.
    assert [p.name for p in (tmp_path / "a" / "images" / "val").iterdir()] == ["0007-000004.jpg"]
    config = yaml.safe_load(first.read_text())
    assert config["names"] == dict(enumerate(CLASSES)) and config["train"] == "images/train"
    assert again.parent == tmp_path / "b"
    with pytest.raises(InputError, match="draws no helmet"):
        SyntheticViews(synthetic_site(read_ifc(SAMPLE_FLAT, threads=1), "Flat"), ["helmet"], seed=0)


def test_another_seed_gives_other_images(views: SyntheticViews) -> None:
    other = SyntheticViews(views.site, CLASSES, seed=4, views_per_site=4)
    assert not np.array_equal(views.view(0).image, other.view(0).image)
    assert np.array_equal(views.view(1).image, views.view(1).image)


def test_labels_are_the_installed_components_seen_with_the_registry_class_ids(views: SyntheticViews) -> None:
    """Over 8 views or more, until a distractor and a component not installed have been in view: every label is
    an installed BIM component seen enough, of its kind's class id; neither of those is labelled."""
    seen_unlabelled = {"distractor": 0, "not_installed": 0}
    labelled = 0
    for index in range(40):
        if index >= 8 and min(seen_unlabelled.values()) >= 1:
            break
        view = views.view(index)
        expected = [
            (CLASSES.index(v.kind), v.box_px)
            for v in view.views
            if v.in_bim and v.installed and v.visible_share >= MIN_VISIBLE_SHARE
        ]
        assert view.labels == [(c, box) for c, box in expected if min(box[2] - box[0], box[3] - box[1]) >= 4]
        seen_unlabelled["distractor"] += sum(not v.in_bim for v in view.views)
        seen_unlabelled["not_installed"] += sum(v.in_bim and not v.installed for v in view.views)
        labelled += len(view.labels)
    assert labelled >= 5 and min(seen_unlabelled.values()) >= 1
    # A label row is the box's centre and size over the image's size.
    row = yolo_label_lines([(2, (100.0, 50.0, 140.0, 70.0))], 640, 480)
    assert row == ["2 0.187500 0.125000 0.062500 0.041667"]


def test_each_label_box_is_where_the_component_is_drawn(views: SyntheticViews) -> None:
    """The independent check: rendering the same view with one labelled component not installed changes the
    image only inside its label box (a blur's few pixels aside), and over most of the box."""
    site = views.site
    checked = 0
    for index in (0, 1, 2, 3):
        view = views.view(index)
        world = views.world(views.site_of(index))
        for view_of in [v for v in view.views if v.in_bim and v.installed and v.visible_share >= 0.95][:2]:
            truth = dataclasses.replace(world.truth, installed={**world.truth.installed, view_of.guid: False})
            without = bim_world(site.building, site.storey, truth)
            imaging = dataclasses.replace(view.imaging, noise_sigma=0.0)
            a = render_view(world, site.camera, view.T_building_camera, imaging=imaging, seed=11)
            b = render_view(without, site.camera, view.T_building_camera, imaging=imaging, seed=11)
            ys, xs = np.nonzero(np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 12)
            u0, v0, u1, v1 = view_of.box_px
            margin = 4 + 3 * (imaging.defocus_sigma_px + imaging.motion_blur_px)  # edges: 1-2 px of smoothing
            assert xs.min() >= u0 - margin and xs.max() <= u1 + margin
            assert ys.min() >= v0 - margin and ys.max() <= v1 + margin
            assert xs.max() - xs.min() >= 0.5 * (u1 - u0) and ys.max() - ys.min() >= 0.5 * (v1 - v0)
            assert (CLASSES.index(view_of.kind), view_of.box_px) in view.labels
            checked += 1
    assert checked >= 3


def test_a_wall_defects_dataset_labels_its_cracks_and_nothing_else(views: SyntheticViews) -> None:
    """Over 6 views of a wall-crack dataset: its sites have cracks (the installation dataset's none), most
    views face one, and the labels are exactly the cracks seen at least MIN_VISIBLE_DEFECT_SHARE (class 0),
    components and distractors in view left unlabelled."""
    assert views.world(0).truth.cracks == []
    cracks = SyntheticViews(views.site, ["wall_crack"], seed=3, views_per_site=6)
    assert CRACKS_PER_SITE[0] <= len(cracks.world(0).truth.cracks) <= CRACKS_PER_SITE[1]
    labelled = unlabelled = 0
    for index in range(6):
        view = cracks.view(index)
        expected = [
            (0, v.box_px) for v in view.views if v.kind == "wall_crack" and v.visible_share >= MIN_VISIBLE_DEFECT_SHARE
        ]
        assert view.labels == [(c, box) for c, box in expected if min(box[2] - box[0], box[3] - box[1]) >= 4]
        labelled += len(view.labels)
        unlabelled += sum(v.kind != "wall_crack" for v in view.views)
    assert labelled >= 3 and unlabelled >= 1


def test_datasets_of_several_buildings_merge_into_one_data_yaml_and_other_classes_are_refused(tmp_path: Path) -> None:
    parts = [
        write_dataset(tmp_path / name, CLASSES, 2, seed=seed, views_per_site=1).parent
        for name, seed in (("a", 1), ("b", 2))
    ]
    merged = yaml.safe_load(merge_datasets(tmp_path / "all.yaml", parts).read_text())
    assert merged["train"] == [str(p.resolve() / "images" / "train") for p in parts]
    assert merged["val"] == [str(p.resolve() / "images" / "val") for p in parts]
    assert merged["names"] == dict(enumerate(CLASSES))
    other = write_dataset(tmp_path / "c", ["wall_crack"], 1, seed=3, views_per_site=1).parent
    with pytest.raises(InputError, match="classes differ"):
        merge_datasets(tmp_path / "bad.yaml", [parts[0], other])


def test_close_up_views_show_switches_and_outlets_as_large_as_a_mission_sees_them(views: SyntheticViews) -> None:
    def heights(share: float, kind: str) -> list[float]:
        close = SyntheticViews(views.site, CLASSES, seed=5, views_per_site=4, close_up_share=share)
        return [b[3] - b[1] for i in range(32) for c, b in close.view(i).labels if CLASSES[c] == kind]

    usual, close_up = (
        {k: heights(0.0, k) for k in ("switch", "outlet")},
        {k: heights(1.0, k) for k in ("switch", "outlet")},
    )
    # From the goal points' distances a switch is 11 to 16 px tall in these 640 x 480 views (6 to 8 px at 416 px);
    # from a mission's own goal for it (0.35 to 2.4 m) every one is taller, some three times.
    assert len(usual["switch"]) >= 4 and len(close_up["switch"]) >= 4, (usual, close_up)
    assert max(usual["switch"]) < 20.0 < min(close_up["switch"]) and max(close_up["switch"]) > 50.0, (usual, close_up)
    # An outlet near the floor is framed from further (2.1 m by the mission's goal): larger too, less so.
    assert np.median(close_up["outlet"]) > 1.4 * np.median(usual["outlet"]), (usual, close_up)
    assert len(close_up["outlet"]) > len(usual["outlet"]), (usual, close_up)
    with pytest.raises(InputError, match="between 0 and 1"):
        SyntheticViews(views.site, CLASSES, seed=5, close_up_share=1.5)


def test_aimed_close_ups_frame_their_kinds_from_the_camera_distances_a_mission_sees_them_from(
    views: SyntheticViews,
) -> None:
    """Close-ups aimed from 0.3-2.2 m of the camera (``close_up_camera_m``) at switches only
    (``close_up_weights``): every view has a switch (installed or a bare box) well in view, its wall that far from
    the camera; the installed ones are labelled 20 to over 100 px tall, as a mission's own goals see a switch
    (124 px at 0.33 m) and an outlet (21 px at 1.83 m) in these 640 x 480 frames."""
    aimed = SyntheticViews(
        views.site, CLASSES, seed=5, views_per_site=4, close_up_share=1.0,
        close_up_weights={"switch": 1.0}, close_up_camera_m=(0.3, 2.2),
    )  # fmt: skip
    items = {i.guid: i for i in aimed.world(0).items} | {i.guid: i for i in aimed.world(1).items}
    labelled = []
    for index in range(8):
        view = aimed.view(index)
        camera_xyz = view.T_building_camera[:3, 3]
        distances = [
            float(np.dot(camera_xyz - items[v.guid].face.mean(axis=0), items[v.guid].normal))
            for v in view.views
            if v.kind == "switch" and v.visible_share >= MIN_VISIBLE_SHARE
        ]
        assert any(0.3 - 1e-6 <= d <= 2.2 + 1e-6 for d in distances), (index, distances)
        labelled += [b[3] - b[1] for c, b in view.labels if CLASSES[c] == "switch"]
    assert len(labelled) >= 4 and min(labelled) < 40.0 and max(labelled) > 60.0, labelled
    assert np.array_equal(aimed.view(3).image, aimed.view(3).image)
    with pytest.raises(InputError, match="weights"):
        SyntheticViews(views.site, CLASSES, seed=5, close_up_weights={"door": 1.0})
    with pytest.raises(InputError, match="nearest"):
        SyntheticViews(views.site, CLASSES, seed=5, close_up_camera_m=(0.0, 1.0))
