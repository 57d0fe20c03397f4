"""The detect worker's detector (the shipped PPE model's ONNX export on ONNX Runtime): its letterbox, box
scaling and non-maximum suppression are Ultralytics' (against Ultralytics' own functions), it finds the boxes
Ultralytics' predict finds on held-out images, a batch gives each frame what it gets alone, and an ONNX file
that is missing, corrupt or not a YOLO export is refused by name. ``bench/detection.py`` measures mAP and
frames per second of both on the whole held-out split."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.core.problems import InputError
from app.detection.dataset import split
from app.detection.detector import SHIPPED_WEIGHTS, Detector
from app.detection.onnx_detector import (
    EXPORT_CACHE,
    OnnxDetector,
    cached_export,
    letterbox,
    non_max_suppression,
    scale_boxes,
)
from app.vision.pipeline import decode_image
from tests.detection.test_dataset import DATASET, needs_dataset

pytest.importorskip("onnxruntime")
SHAPES = [(480, 640), (426, 640), (640, 427), (100, 37), (320, 320), (1080, 1920)]


@pytest.fixture(scope="module")
def onnx_detector() -> OnnxDetector:
    """The shipped weights' float export (made once into ``var/onnx``, then read from there), at a low threshold."""
    return OnnxDetector(SHIPPED_WEIGHTS, min_confidence=0.05, int8=False)


@pytest.fixture(scope="module")
def ultralytics_detector() -> Detector:
    import torch

    torch.set_num_threads(1)  # as in the bench: the same cores for both
    return Detector(SHIPPED_WEIGHTS, min_confidence=0.05)


@pytest.mark.parametrize("shape", SHAPES)
def test_letterbox_and_box_scaling_are_ultralytics(shape: tuple[int, int]) -> None:
    import torch
    from ultralytics.data.augment import LetterBox
    from ultralytics.utils.ops import scale_boxes as ultralytics_scale_boxes

    image = np.random.default_rng(0).integers(0, 256, (*shape, 3), dtype=np.uint8)
    ours = letterbox(image, 320)
    np.testing.assert_array_equal(ours, LetterBox(320, auto=True, stride=32)(image=image))
    assert max(ours.shape[:2]) == 320 and ours.shape[0] % 32 == 0 and ours.shape[1] % 32 == 0
    boxes = np.array([[3.0, 5.0, 100.0, 90.0], [0.0, 0.0, ours.shape[1], ours.shape[0]]])
    theirs = ultralytics_scale_boxes(ours.shape[:2], torch.tensor(boxes), shape).numpy()
    np.testing.assert_allclose(scale_boxes(boxes, ours.shape[:2], shape), theirs, atol=1e-9)


def test_non_max_suppression_is_ultralytics() -> None:
    """Clusters of overlapping candidates of several classes, as a YOLO head gives them."""
    import torch
    from ultralytics.utils.nms import non_max_suppression as ultralytics_nms

    rng = np.random.default_rng(1)
    centres = rng.uniform(20, 300, (30, 2)).repeat(40, axis=0) + rng.normal(0, 4, (1200, 2))
    sizes = rng.uniform(10, 80, (30, 2)).repeat(40, axis=0) * rng.uniform(0.8, 1.2, (1200, 2))
    scores = rng.uniform(0, 1, (1200, 4)) ** 3
    prediction = np.concatenate([centres, sizes, scores], axis=1).T.astype(np.float32)
    for classes in (None, [0, 2]):
        ours = non_max_suppression(prediction, 0.25, classes)
        (theirs,) = ultralytics_nms(torch.from_numpy(prediction[None]), 0.25, 0.7, classes)
        assert len(ours) > 20
        np.testing.assert_allclose(ours, theirs.numpy(), atol=1e-4)


def _assert_same_boxes(found: list, expected: list) -> None:
    """The same boxes (class, confidence, corners) within float rounding, in any order among equals."""
    assert len(found) == len(expected)
    key = lambda box: (box.class_name, box.box_px)  # noqa: E731
    for got, want in zip(sorted(found, key=key), sorted(expected, key=key), strict=True):
        assert got.class_name == want.class_name
        assert got.confidence == pytest.approx(want.confidence, abs=1e-3)
        assert got.box_px == pytest.approx(want.box_px, abs=0.5)


@needs_dataset
def test_it_finds_the_boxes_ultralytics_predict_finds(
    onnx_detector: OnnxDetector, ultralytics_detector: Detector
) -> None:
    """Six held-out images of different sizes, every box at 0.05 and above."""
    images = split(DATASET).val[:6]
    found = 0
    for image in images:
        jpeg = image.read_bytes()
        expected = ultralytics_detector.detect(jpeg)
        _assert_same_boxes(onnx_detector.detect(jpeg), expected)
        found += len(expected)
    assert found > 30


@needs_dataset
def test_a_batch_gives_each_frame_what_it_gets_alone(onnx_detector: OnnxDetector) -> None:
    """Frames of three robots (two cameras of one size, one of another) in one batch: one inference per
    letterboxed shape, and each frame's boxes as when it runs alone."""
    frames = [decode_image(p.read_bytes(), gray=False) for p in split(DATASET).val[:12]]
    by_shape: dict[tuple, list[np.ndarray]] = {}
    for frame in frames:
        by_shape.setdefault(letterbox(frame, 320).shape, []).append(frame)
    same = next(group for group in by_shape.values() if len(group) >= 2)
    other = next(group for shape, group in by_shape.items() if group is not same)
    batch = [same[0], other[0], same[1]]
    runs: list[int] = []
    session = onnx_detector.session
    onnx_detector.session = _CountingSession(session, runs)
    try:
        together = onnx_detector.detect_batch(batch)
    finally:
        onnx_detector.session = session
    assert sorted(runs) == [1, 2]
    for frame, boxes in zip(batch, together, strict=True):
        _assert_same_boxes(boxes, onnx_detector.detect_batch([frame])[0])
    assert sum(map(len, together)) > 5


class _CountingSession:
    """An ONNX Runtime session that records the batch size of each inference."""

    def __init__(self, session, runs: list[int]) -> None:
        self.session, self.runs = session, runs

    def run(self, outputs, feeds):
        self.runs.append(len(next(iter(feeds.values()))))
        return self.session.run(outputs, feeds)


def test_a_missing_corrupt_or_foreign_onnx_file_is_refused(tmp_path: Path) -> None:
    import onnx
    from onnx import TensorProto, helper

    with pytest.raises(InputError, match="no ONNX model at"):
        OnnxDetector(tmp_path / "none.onnx")
    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(b"\x08\x07garbage, not a protobuf" * 10)
    with pytest.raises(InputError, match="not a readable YOLO ONNX export") as refused:
        OnnxDetector(corrupt)
    assert refused.value.problems[0].loc == ("weights",)
    # A valid ONNX model, but not Ultralytics' export: no class names in its metadata.
    tensor = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 32, 32])
    graph = helper.make_graph([helper.make_node("Identity", ["images"], ["out"])], "g", [tensor], [tensor])
    graph.output[0].name = "out"
    foreign = tmp_path / "foreign.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), foreign)
    with pytest.raises(InputError, match="not a readable YOLO ONNX export"):
        OnnxDetector(foreign)
    broken_checkpoint = tmp_path / "broken.pt"
    broken_checkpoint.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="cannot be exported"):
        OnnxDetector(broken_checkpoint, cache_dir=tmp_path / "cache")
    assert not list((tmp_path / "cache").iterdir())  # no half export left behind


def test_an_exported_checkpoint_is_read_from_the_cache(onnx_detector: OnnxDetector, monkeypatch) -> None:
    """The second time, the export is the cached file: Ultralytics' exporter is not run again."""
    import ultralytics

    cached = cached_export(SHIPPED_WEIGHTS, 320)
    monkeypatch.setattr(ultralytics, "YOLO", None)  # calling it would fail
    assert cached_export(SHIPPED_WEIGHTS, 320) == cached and cached.stat().st_size > 1e6
    assert cached.parent == EXPORT_CACHE and cached.name.endswith("-320.onnx")
