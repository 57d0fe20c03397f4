"""The detect worker's INT8 model of the shipped PPE detector (``models/ppe-yolov8n-int8.onnx``, made by
``insitu detect export --task ppe --format onnx --int8``): it is what the worker runs, its boxes are the float
model's within quantization error on held-out images, it ends at the head's last convolutions (in float) and
the boxes decoded from them are the export's own decoding, and it runs only for the checkpoint it was quantized
from. ``bench/detection.py --float-too`` measures both's mAP on the whole
held-out split."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from app.detection.dataset import split
from app.detection.detector import SHIPPED_WEIGHTS, Box
from app.detection.onnx_detector import (
    OnnxDetector,
    cached_export,
    decode_head,
    int8_path,
    letterbox,
    pixel_blocks,
    runnable_model,
    to_model_input,
)
from app.detection.quantize import _on_pixel_blocks, _pixels_in, float_nodes
from app.vision.pipeline import decode_image
from tests.detection.test_dataset import DATASET, needs_dataset

pytest.importorskip("onnxruntime")
SHIPPED_INT8 = int8_path(SHIPPED_WEIGHTS)
THRESHOLD = 0.25  # the worker's
CLEAR_OF_THRESHOLD = 0.35  # a box this confident in one model is not lost to the threshold in the other


def _iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    inter = np.clip(np.minimum(a[2:], b[2:]) - np.maximum(a[:2], b[:2]), 0, None).prod()
    return float(inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter))


def _counterpart(box: Box, others: list[Box]) -> tuple[float, float]:
    """IoU and confidence difference of the box of ``others`` of the same class that overlaps ``box`` most."""
    same = [other for other in others if other.class_name == box.class_name]
    if not same:
        return 0.0, 1.0
    best = max(same, key=lambda other: _iou(box.box_px, other.box_px))
    return _iou(box.box_px, best.box_px), abs(best.confidence - box.confidence)


def test_the_worker_runs_the_shipped_int8_model() -> None:
    from workers.detect import _detector

    assert SHIPPED_INT8.is_file() and SHIPPED_INT8.stat().st_size < 25e6
    assert _detector(None, THRESHOLD).model == SHIPPED_INT8
    assert OnnxDetector(SHIPPED_WEIGHTS, int8=False).model.suffix == ".onnx"
    assert OnnxDetector(SHIPPED_WEIGHTS, int8=False).model != SHIPPED_INT8


@needs_dataset
def test_its_boxes_are_the_float_models_within_quantization_error() -> None:
    """Twelve held-out images at the worker's threshold: every box clear of it in either model has its
    counterpart in the other (same class, IoU at least 0.85, confidence within 0.08)."""
    as_float = OnnxDetector(SHIPPED_WEIGHTS, THRESHOLD, int8=False)
    as_int8 = OnnxDetector(SHIPPED_WEIGHTS, THRESHOLD)
    compared = 0
    for image in split(DATASET).val[:12]:
        jpeg = image.read_bytes()
        float_boxes, int8_boxes = as_float.detect(jpeg), as_int8.detect(jpeg)
        for boxes, others in ((float_boxes, int8_boxes), (int8_boxes, float_boxes)):
            for box in boxes:
                if box.confidence >= CLEAR_OF_THRESHOLD:
                    iou, confidence_difference = _counterpart(box, others)
                    assert iou >= 0.85 and confidence_difference <= 0.08, (image.name, box, iou)
                    compared += 1
    assert compared >= 40


def test_every_convolution_but_the_heads_last_ones_is_quantized_and_the_model_ends_there() -> None:
    """Each convolution's weights come dequantized from 8 bits but the head's last ones (box distributions and
    class logits per level), which are the model's outputs, finest level first, in float."""
    import onnx

    graph = onnx.load(str(SHIPPED_INT8)).graph
    dequantized = {node.output[0] for node in graph.node if node.op_type == "DequantizeLinear"}
    convs = {node.name: node for node in graph.node if node.op_type == "Conv"}
    in_float = [name for name, node in convs.items() if node.input[1] not in dequantized]
    last = [f"/model.22/cv{branch}.{level}/cv{branch}.{level}.2/Conv" for level in range(3) for branch in (2, 3)]
    assert sorted(in_float) == sorted(last) and len(convs) == 63
    assert [output.name for output in graph.output] == [f"{name}_output_0" for name in last]
    assert not any(node.name.startswith("/model.22/dfl/") for node in graph.node)
    export_nodes = [node.name for node in onnx.load(str(cached_export(SHIPPED_WEIGHTS, 480))).graph.node]
    assert {name for name in export_nodes if name.startswith("/model.22/dfl/")} <= set(float_nodes(export_nodes))


@needs_dataset
def test_the_head_decoded_here_is_the_exports_own_decoding() -> None:
    """The float export cut at the same six convolutions and decoded by ``decode_head`` gives, on held-out
    frames, the float export's own candidates above the threshold (the same boxes and scores, in its order)."""
    import onnx
    import onnxruntime

    export = cached_export(SHIPPED_WEIGHTS, 480)
    whole = onnx.load(str(export))
    last = [
        f"/model.22/cv{branch}.{level}/cv{branch}.{level}.2/Conv_output_0" for level in range(3) for branch in (2, 3)
    ]
    cut = onnx.utils.Extractor(whole).extract_model(["images"], last)
    sessions = [
        onnxruntime.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"]) for m in (whole, cut)
    ]
    compared = 0
    for image in split(DATASET).val[:4]:
        x = to_model_input([letterbox(decode_image(image.read_bytes(), gray=False), 480)])
        (expected,), heads = sessions[0].run(None, {"images": x}), sessions[1].run(None, {"images": x})
        decoded = decode_head([head[0] for head in heads], x.shape[2:], THRESHOLD)
        above = expected[0][:, expected[0][4:].max(axis=0) > THRESHOLD]
        np.testing.assert_allclose(decoded, above, rtol=1e-4, atol=2e-3)
        compared += above.shape[1]
    assert compared > 20


def test_it_runs_only_for_the_checkpoint_it_was_quantized_from(tmp_path: Path, monkeypatch) -> None:
    """A copy of the checkpoint with the INT8 model beside it runs it (the checkpoint's content counts, not its
    name); another checkpoint under the INT8 model's name, or ``int8=False``, runs its float export."""
    exported = tmp_path / "float.onnx"
    monkeypatch.setattr("app.detection.onnx_detector.cached_export", lambda weights, size, cache: exported)
    copy = tmp_path / "helmets.pt"
    shutil.copyfile(SHIPPED_WEIGHTS, copy)
    shutil.copyfile(SHIPPED_INT8, int8_path(copy))
    assert runnable_model(copy, 480) == tmp_path / "helmets-int8.onnx"
    assert runnable_model(copy, 480, int8=False) == exported
    other = tmp_path / "other.pt"
    other.write_bytes(SHIPPED_WEIGHTS.read_bytes() + b"retrained")  # another checkpoint, the same INT8 name
    shutil.copyfile(SHIPPED_INT8, int8_path(other))
    assert runnable_model(other, 480) == exported
    assert runnable_model(tmp_path / "given.onnx", 480) == tmp_path / "given.onnx"


def test_exporting_int8_needs_calibration_images_and_an_onnx_export(tmp_path: Path, capsys) -> None:
    from app.cli import main

    for argv, refusal in (
        (["--task", "installation", "--int8"], "the installation task needs --calibration FOLDER"),
        (["--task", "installation", "--int8", "--calibration", str(tmp_path)], "no images under"),
        (["--task", "ppe", "--format", "torchscript", "--int8"], "--int8 quantizes the ONNX export"),
    ):
        assert main(["detect", "export", *argv]) == 2
        assert refusal in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def _first_conv_model(stride: int) -> object:
    """A QDQ graph as the quantizer leaves a YOLO's input: float RGB planes quantized at scale 1/255 (zero point
    0), a 3 x 3 convolution of ``stride`` padded by 1 on 8-bit weights (random, fixed seed), its float output."""
    from onnx import TensorProto, helper, numpy_helper

    weights = np.random.default_rng(1).integers(-63, 64, (4, 3, 3, 3)).astype(np.int8)
    constants = [
        numpy_helper.from_array(np.array(1 / 255, np.float32), "images_scale"),
        numpy_helper.from_array(np.array(0, np.uint8), "images_zero_point"),
        numpy_helper.from_array(weights, "w_quantized"),
        numpy_helper.from_array(np.full(4, 0.01, np.float32), "w_scale"),
        numpy_helper.from_array(np.zeros(4, np.int8), "w_zero_point"),
    ]
    nodes = [
        helper.make_node("QuantizeLinear", ["images", "images_scale", "images_zero_point"], ["q"]),
        helper.make_node("DequantizeLinear", ["q", "images_scale", "images_zero_point"], ["x"]),
        helper.make_node("DequantizeLinear", ["w_quantized", "w_scale", "w_zero_point"], ["w"], axis=0),
        helper.make_node("Conv", ["x", "w"], ["y"], kernel_shape=[3, 3], strides=[stride] * 2, pads=[1] * 4),
    ]
    graph = helper.make_graph(
        nodes,
        "first_conv",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, ["batch", 3, "height", "width"])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, None)],
        constants,
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


@pytest.mark.parametrize("stride", [2, 1])
def test_the_int8_model_reads_pixels_and_blocks_of_them_with_the_same_outputs(stride: int) -> None:
    """The INT8 model's input rewritten to the frames' BGR bytes (``_pixels_in``) and, for YOLOv8's first
    convolution (stride 2), to 2 x 2 blocks of them (``_on_pixel_blocks``; a stride-1 one is left as it is)
    gives the float-planes model's outputs on random frames of two shapes, to float rounding."""
    import onnxruntime

    run = lambda model, x: onnxruntime.InferenceSession(model.SerializeToString()).run(None, {"images": x})[0]  # noqa: E731
    for height, width in ((64, 96), (32, 32)):
        frames = list(np.random.default_rng(height).integers(0, 256, (2, height, width, 3), dtype=np.uint8))
        expected = run(_first_conv_model(stride), to_model_input(frames))
        pixels = _pixels_in(_first_conv_model(stride))
        np.testing.assert_allclose(run(pixels, np.stack(frames)), expected, rtol=1e-5, atol=1e-4)
        blocks = _on_pixel_blocks(_pixels_in(_first_conv_model(stride)))
        reads_blocks = blocks.graph.input[0].type.tensor_type.shape.dim[-1].dim_value == 12
        assert reads_blocks == (stride == 2)
        x = pixel_blocks(frames) if reads_blocks else np.stack(frames)
        np.testing.assert_allclose(run(blocks, x), expected, rtol=1e-5, atol=1e-4)


def test_pixel_blocks_are_each_2x2_blocks_pixels_row_by_row() -> None:
    frame = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    blocks = pixel_blocks([frame, frame])
    assert blocks.shape == (2, 2, 3, 12)
    np.testing.assert_array_equal(blocks[1, 1, 2], np.concatenate([frame[2, 4], frame[2, 5], frame[3, 4], frame[3, 5]]))
