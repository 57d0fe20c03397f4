"""``insitu sim inspect``: a whole inspection mission headless on the simulated sample flat."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from app.cli import main
from sim.bim_world import ComponentView
from sim.inspection_data import SAMPLE_FLAT, scout_camera
from sim.inspection_mission import SimulatedDetector, frontal_range_m


def test_yolo_without_trained_weights_is_refused_with_the_registrys_error(capsys):
    assert main(["sim", "inspect", "--ifc", str(SAMPLE_FLAT), "--detector", "yolo", "--json"]) == 2
    err = capsys.readouterr().err
    assert "no trained weights" in err and "installation" in err


def test_the_frontal_range_is_the_wall_beside_an_open_doorway():
    angles = np.arange(360) * (2 * math.pi / 360)
    ranges = 2.0 / np.maximum(np.cos(angles), 1e-9)  # a wall 2 m ahead
    ranges[np.abs(np.angle(np.exp(1j * angles))) > math.pi / 2] = np.inf
    doorway = np.abs(np.angle(np.exp(1j * angles))) <= math.radians(10)
    ranges[doorway] = 6.0 / np.cos(angles[doorway])  # through the doorway: the next room's wall
    assert ranges[0] == pytest.approx(6.0)
    assert frontal_range_m(ranges, angles) == pytest.approx(2.0, abs=1e-6)


def test_the_simulated_detector_takes_a_look_alike_for_a_switch_and_never_sees_a_missing_item():
    views = [
        ComponentView("door", "IfcDoor", "door", True, (100.0, 100.0, 300.0, 700.0), 1.0),
        ComponentView("gone", "IfcWindow", "window", False, (400.0, 100.0, 700.0, 400.0), 1.0),
        ComponentView("distractor-0", None, "thermostat", True, (800.0, 300.0, 830.0, 340.0), 1.0),
    ]
    detector = SimulatedDetector(false_box_rate=0.0)
    rng = np.random.default_rng(0)
    frames = [detector.detect(views, scout_camera(1.0), rng) for _ in range(200)]
    classes = [b.class_name for boxes in frames for b in boxes]
    assert "window" not in classes
    assert 0.85 < classes.count("door") / 200 < 0.95  # 10 % dropout
    assert 0.85 < classes.count("switch") / 200 < 0.95  # the thermostat, 90 % of frames
    assert detector.kind == "simulated"


@pytest.mark.slow
def test_a_mission_on_the_sample_flat_with_the_simulated_detector(capsys):
    argv = ["sim", "inspect", "--ifc", str(SAMPLE_FLAT), "--navigation", "placed", "--seed", "0", "--json"]
    main(argv)
    result = json.loads(capsys.readouterr().out)
    assert result["detector"] == "simulated"
    assert set(result) >= {"items", "status_accuracy", "false_detections_after_filter", "misdetections",
                           "mean_localisation_error_m", "yolo_only", "pipeline"}  # fmt: skip
    table_iii = {"false_detections", "misdetections", "mean_confidence", "coverage"}
    assert set(result["yolo_only"]) == table_iii and set(result["pipeline"]) == table_iii
    items = result["items"]
    assert {k for i in items for k in i} == {"guid", "truth", "status", "localisation_error_m"}
    assert len(items) == 14 and sum(i["truth"] == "not_installed" for i in items) == 4  # 30 % of 14
    assert [i["status"] for i in items] == [i["truth"] for i in items] and result["status_accuracy"] == 1.0
    assert result["false_detections_after_filter"] == 0 and result["misdetections"] == 0
    assert result["pipeline"]["false_detections"] == 0  # thermostats taken for switches are all rejected
    assert result["yolo_only"]["misdetections"] >= result["pipeline"]["misdetections"]
    assert result["mean_localisation_error_m"] <= 0.03  # the target
