"""Stabilisation: the paper's moving average and K-means, and the ByteTrack consensus, on simulated frames."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.problems import InputError
from app.detection.detector import Box
from app.inspection.stabilise import DetectedFrame, iou_matrix, moving_average, stabilise
from bench.stabilisation import Measures, measure, simulated_sequence, sliding_output

DOOR = (100.0, 100.0, 400.0, 800.0)
SWITCH = (700.0, 400.0, 740.0, 440.0)


def _frames(count: int = 15) -> list[DetectedFrame]:
    """A door and a switch, jittered by +-2 px; the switch missing in frames 3-5; a false window in frames
    8-9; a second false switch once."""
    rng = np.random.default_rng(0)
    frames = []
    for t in range(count):
        boxes = [Box("door", 0.9, tuple(np.add(DOOR, rng.uniform(-2, 2, 4))))]
        if t not in (3, 4, 5):
            boxes.append(Box("switch", 0.8, tuple(np.add(SWITCH, rng.uniform(-2, 2, 4)))))
        if t in (8, 9):
            boxes.append(Box("window", 0.4, (900.0, 100.0, 1100.0, 300.0)))
        if t == 11:
            boxes.append(Box("switch", 0.3, (200.0, 850.0, 240.0, 890.0)))
        frames.append(DetectedFrame(100 + t, boxes))
    return frames


@pytest.mark.parametrize("method", ["kmeans", "tracks"])
def test_consistent_boxes_survive_with_support_and_sparse_false_ones_do_not(method):
    stable = stabilise(_frames(), method=method)
    assert [b.class_name for b in stable] == ["door", "switch"]
    door, switch = stable
    assert door.support == 1.0 and switch.support == pytest.approx(12 / 15)
    assert door.confidence == pytest.approx(0.9) and switch.confidence == pytest.approx(0.8)
    np.testing.assert_allclose(door.box_px, DOOR, atol=1.5)
    np.testing.assert_allclose(switch.box_px, SWITCH, atol=1.5)
    assert 100 <= door.frame_seq < 115


def test_support_share_is_a_parameter():
    assert [b.class_name for b in stabilise(_frames(), min_support=0.9)] == ["door"]
    assert {b.class_name for b in stabilise(_frames(), min_support=0.1)} == {"door", "switch", "window"}


def test_moving_average_follows_the_last_frames_of_one_object():
    frames = [DetectedFrame(t, [Box("door", 0.9, (float(t), 0.0, 100.0 + t, 100.0))]) for t in range(5)]
    samples = moving_average(frames, smoothing_frames=3)
    assert [s.box[0] for s in samples] == [0.0, 0.5, 1.0, 2.0, 3.0]


def test_iou_matrix_hand_computed():
    iou = iou_matrix(np.array([[0, 0, 10, 10]]), np.array([[5, 0, 15, 10], [20, 20, 30, 30]]))
    np.testing.assert_allclose(iou, [[50 / 150, 0.0]])


def test_simulated_sequences_kmeans_removes_flicker_and_false_boxes():
    """The benchmark's detector noise (15 % dropouts, false boxes every third frame for 1-3 frames): the
    raw detector flickers and shows false boxes; the stabilised output keeps the objects and drops them."""
    raw, stabilised = Measures(), Measures()
    for seed in (1, 2):
        sequence = simulated_sequence(seed, 40)
        measure(sequence, sliding_output(sequence, None), raw)
        measure(sequence, sliding_output(sequence, "kmeans"), stabilised)
    raw_summary, summary = raw.summary(), stabilised.summary()
    assert raw_summary["flicker"] > 0.1 and raw_summary["false_box_frames_per_100"] > 20
    assert summary["flicker"] < raw_summary["flicker"] / 2  # left: windows where an object was missing in most frames
    assert summary["false_box_frames_per_100"] == 0.0
    assert summary["jitter_px"] < raw_summary["jitter_px"] / 4


def test_bad_parameters_are_refused():
    with pytest.raises(InputError):
        stabilise(_frames(), method="median")
    with pytest.raises(InputError):
        stabilise(_frames(), min_support=0.0)
    assert stabilise([]) == []
