"""The simulated site's truth for items the BIM holds twice at one place: one object, installed or missing whole."""

from __future__ import annotations

import dataclasses

import numpy as np

from app.bim.building import Building
from sim.bim_world import site_truth
from tests.bim.synthetic import wall_with_door


def _with_copies(building: Building) -> Building:
    """``building`` with its door listed twice (another family, 4 cm narrower: faces at IoU 0.96) and four
    more switches along its wall, 0.3 m apart: six places, seven components."""
    door, switch = building.components
    copy = dataclasses.replace(door, guid="door-copy", width_m=door.width_m - 0.04)
    more = [
        dataclasses.replace(switch, guid=f"switch-{k}", position=switch.position + np.array([0.3 * k, 0.0, 0.0]))
        for k in range(1, 5)
    ]
    return dataclasses.replace(building, components=[door, copy, switch, *more])


def test_a_door_listed_twice_is_drawn_installed_or_missing_whole_the_share_counts_places():
    building = _with_copies(wall_with_door())
    states = set()
    for seed in range(12):
        truth = site_truth(building, "Ground", missing_share=0.5, distractors=0, obstacles=0, seed=seed)
        assert truth.installed["door"] == truth.installed["door-copy"]
        states.add(truth.installed["door"])
        missing_places = {"door" if g == "door-copy" else g for g in truth.missing}
        assert len(missing_places) == 3  # half of the six places
    assert states == {True, False}


def test_without_copies_each_component_is_its_own_place_and_a_seed_draws_as_before():
    building = wall_with_door()
    for seed in range(6):
        truth = site_truth(building, "Ground", missing_share=0.5, distractors=0, obstacles=0, seed=seed)
        before = np.random.default_rng(seed).choice(["door", "switch"], size=1, replace=False)  # the former draw
        assert truth.missing == sorted(before)
