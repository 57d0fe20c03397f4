"""The detect worker's INT8 model: a YOLO checkpoint's ONNX export quantized statically by ONNX Runtime.

Every convolution of the backbone, the neck and the head's branches (and their SiLU activations, additions,
concatenations, poolings and upsamplings) runs on 8-bit integers: weights signed, per output channel;
activations unsigned, one scale per tensor, their ranges (min to max) seen on calibration images letterboxed as
the worker letterboxes frames. The head's last 1 x 1 convolutions (box distributions and class scores) and
its decoding (distribution to box, anchors, strides, class sigmoid, the concatenated output) stay in float:
quantized, their one shared 8-bit scale for box pixels and class scores together leaves no box (mAP 0). The
INT8 model ends at those last convolutions: ``OnnxDetector`` decodes the boxes of the candidates above its
threshold only.

The INT8 model takes the letterboxed frames as they are, 8-bit BGR (batch, height, width, 3), not the float
export's RGB 0-to-1 planes: the calibrated scale of the input is 1/255 with zero point 0, so its quantized input
is the pixels themselves; the input's quantization is dropped, the first convolution's weights take the channels
in BGR order, and the model reads the frames' bytes (ONNX Runtime's int8 convolutions run on pixels, channels
last, anyway). The same outputs to the bit; making float planes of a frame, and quantizing them back, was about
5 % of its time on one core. Where the first convolution is YOLOv8's (3 x 3, stride 2), the model reads each
2 x 2 block of pixels as 12 channels instead (``onnx_detector.pixel_blocks``): that convolution is a 2 x 2 one
of stride 1 with the same weights rearranged, zeros where a block's pixel is outside the 3 x 3 window; integer
sums equal term for term, so again the same outputs, ~2 ms sooner (ONNX Runtime's int8 convolution on three
channels took ~9 ms, 7 % of the model's time, for 1 % of its arithmetic).

Weights are quantized to 7 bits (ONNX Runtime's ``reduce_range``): on x86 CPUs without VNNI (AVX2 only, as
here) its 8-bit kernel sums pairs of products in 16 bits, which saturate with 8-bit weights; with them the
shipped PPE model's mAP50 fell from 0.508 to 0.480, with 7 bits it stays 0.507 (``bench/RESULTS.md``).

The quantized file is written beside its checkpoint (``ppe-yolov8n.pt`` -> ``ppe-yolov8n-int8.onnx``) and
records the checkpoint's content hash: ``OnnxDetector`` runs it for that checkpoint only, never for a
checkpoint replaced under the same name. The same checkpoint, images and ONNX Runtime give the same file.
"""

from __future__ import annotations

import itertools
import re
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.core.problems import InputError
from app.detection.onnx_detector import INT8_SOURCE_KEY, checkpoint_digest, int8_path, letterbox, to_model_input

CALIBRATION_IMAGES = 100
CALIBRATION_SEED = 0
_MODULE = re.compile(r"^/model\.(\d+)/")
_HEAD_BRANCH = re.compile(r"/cv[23]\.\d+/cv[23]\.\d+\.[01]/")  # the head's convolutions before its last ones
_LAST_CONV = re.compile(r"/model\.\d+/cv([23])\.(\d+)/cv[23]\.\d+\.2/Conv$")  # per level: box (2), classes (3)


def calibration_sample(images: Sequence[Path], count: int = CALIBRATION_IMAGES) -> list[Path]:
    """``count`` of ``images`` drawn with a fixed seed (the same ones every time)."""
    order = np.random.default_rng(CALIBRATION_SEED).permutation(len(images))[:count]
    return [images[i] for i in sorted(order)]


def float_nodes(graph_nodes: Sequence[str]) -> list[str]:
    """The nodes left in float: the detection head's (the model's last module) but for its branches'
    convolutions before their last ones. Names are those of Ultralytics' export (``/model.22/cv2.0/...``)."""
    modules = [int(m.group(1)) for name in graph_nodes if (m := _MODULE.match(name))]
    if not modules:
        raise InputError.at("Invalid detector", "not an Ultralytics YOLO export (no /model.N/ nodes)", "weights")
    head = f"/model.{max(modules)}/"
    return [name for name in graph_nodes if name.startswith(head) and not _HEAD_BRANCH.search(name)]


class _Calibration:
    """ONNX Runtime's calibration data reader: each image letterboxed as the worker does, one at a time."""

    def __init__(self, images: Sequence[Path], image_size_px: int, input_name: str) -> None:
        self._feeds: Iterator[dict[str, np.ndarray]] = (
            {input_name: to_model_input([letterbox(self._read(image), image_size_px)])} for image in images
        )

    @staticmethod
    def _read(image: Path) -> np.ndarray:
        bgr = cv2.imread(str(image), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError.at("Invalid calibration image", f"{image} is not a readable image", "calibration")
        return bgr

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._feeds, None)

    def rewind(self) -> None:  # one pass is all MinMax calibration takes
        raise NotImplementedError


def _without_decoding(model: Any) -> Any:
    """``model`` ending at its detection head's last convolutions (per level, finest first: box distributions,
    class logits), its metadata kept: ``OnnxDetector`` decodes the boxes of the candidates above its threshold
    (``decode_head``) instead of the whole grid's (the decoding's softmax alone was 9 % of the INT8 model's time)."""
    import onnx

    last = {
        (int(m.group(2)), m.group(1)): node.output[0]
        for node in model.graph.node
        if (m := _LAST_CONV.search(node.name))
    }
    outputs = [last[key] for key in sorted(last)]  # level by level, cv2 (box) before cv3 (classes)
    cut = onnx.utils.Extractor(model).extract_model([i.name for i in model.graph.input], outputs)
    cut.metadata_props.extend(model.metadata_props)
    return cut


def _pixels_in(model: Any) -> Any:
    """``model`` taking the letterboxed frames' bytes (uint8 BGR, batch x height x width x 3) instead of float RGB
    planes from 0 to 1: its input quantization (scale 1/255, zero point 0: the quantized input is the pixel
    value) replaced by a transpose to planes, the first convolution's weights in BGR channel order. The same
    quantized input, so the same outputs to the bit."""
    import onnx
    from onnx import numpy_helper

    graph = model.graph
    images = graph.input[0].name
    quantize = next(node for node in graph.node if node.op_type == "QuantizeLinear" and node.input[0] == images)
    constants = {tensor.name: tensor for tensor in graph.initializer}
    scale, zero_point = (numpy_helper.to_array(constants[name]) for name in quantize.input[1:])
    if scale != np.float32(1 / 255) or zero_point != 0 or zero_point.dtype != np.uint8:
        raise InputError.at(
            "Invalid calibration", f"the input was calibrated to scale {scale}, not 1/255", "calibration"
        )
    dequantized = {
        node.output[0] for node in graph.node if node.op_type == "DequantizeLinear" and quantize.output[0] in node.input
    }
    weight_of = {node.output[0]: node.input[0] for node in graph.node if node.op_type == "DequantizeLinear"}
    for conv in (node for node in graph.node if node.op_type == "Conv" and node.input[0] in dequantized):
        weights = constants[weight_of[conv.input[1]]]  # output, input (RGB), height, width channels
        flipped = np.ascontiguousarray(numpy_helper.to_array(weights)[:, ::-1])
        weights.CopyFrom(numpy_helper.from_array(flipped, weights.name))
    graph.node.insert(
        list(graph.node).index(quantize),
        onnx.helper.make_node("Transpose", [images], [quantize.output[0]], name="images_to_planes", perm=[0, 3, 1, 2]),
    )
    graph.node.remove(quantize)
    graph.input.remove(graph.input[0])
    pixels = onnx.helper.make_tensor_value_info(images, onnx.TensorProto.UINT8, ["batch", "height", "width", 3])
    graph.input.insert(0, pixels)
    return model


def _on_pixel_blocks(model: Any) -> Any:
    """``model`` (taking pixels, ``_pixels_in``) taking each 2 x 2 block of pixels as 12 channels (batch x
    height/2 x width/2 x 12: top-left, top-right, bottom-left, bottom-right pixel, BGR each) where its first
    convolution is 3 x 3 of stride 2 padded by 1: that convolution becomes a 2 x 2 one of stride 1 over blocks,
    padded by one block above and left (pixel row 2i + r of the window of output row i lies in block row
    i - 1 + (r + 1) // 2); the other models as they are."""
    import onnx
    from onnx import numpy_helper

    graph = model.graph
    pixels = next(node for node in graph.node if node.input[0] == graph.input[0].name).output[0]  # the transpose
    reads = {node.output[0] for node in graph.node if node.op_type == "DequantizeLinear" and node.input[0] == pixels}
    first = [node for node in graph.node if node.op_type == "Conv" and node.input[0] in reads]
    attributes = {a.name: onnx.helper.get_attribute_value(a) for a in first[0].attribute} if len(first) == 1 else {}
    yolov8_first = {"kernel_shape": [3, 3], "strides": [2, 2], "pads": [1, 1, 1, 1], "group": 1, "dilations": [1, 1]}
    if not attributes or any(attributes.get(name, value) != value for name, value in yolov8_first.items()):
        return model
    conv = first[0]
    constants = {tensor.name: tensor for tensor in graph.initializer}
    weight_of = {node.output[0]: node.input[0] for node in graph.node if node.op_type == "DequantizeLinear"}
    weights = constants[weight_of[conv.input[1]]]
    window = numpy_helper.to_array(weights)  # output, BGR, row, column
    # output, row and column within the block, BGR, block row and column (0: the one above or left)
    blocks = np.zeros((window.shape[0], 2, 2, 3, 2, 2), window.dtype)
    for block_row, row, block_column, column in itertools.product(range(2), repeat=4):
        r, c = 2 * block_row + row - 1, 2 * block_column + column - 1  # in the 3 x 3 window; -1: outside it
        if r >= 0 and c >= 0:
            blocks[:, row, column, :, block_row, block_column] = window[:, :, r, c]
    weights.CopyFrom(numpy_helper.from_array(blocks.reshape(window.shape[0], 12, 2, 2), weights.name))
    del conv.attribute[:]
    on_blocks = {"kernel_shape": [2, 2], "strides": [1, 1], "pads": [1, 1, 0, 0], "group": 1, "dilations": [1, 1]}
    conv.attribute.extend(onnx.helper.make_attribute(name, value) for name, value in on_blocks.items())
    images = graph.input[0].name
    graph.input.remove(graph.input[0])
    shape = ["batch", "half_height", "half_width", 12]
    graph.input.insert(0, onnx.helper.make_tensor_value_info(images, onnx.TensorProto.UINT8, shape))
    return model


def quantize(fp32_model: Path, checkpoint: Path, calibration: Sequence[Path], image_size_px: int) -> Path:
    """``fp32_model`` (the ONNX export of ``checkpoint``) quantized to INT8 on the ``calibration`` images and
    written to ``int8_path(checkpoint)``, whole or not at all; its path."""
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if not calibration:
        raise InputError.at("Invalid calibration", "no images to calibrate the INT8 model on", "calibration")
    target = int8_path(checkpoint)
    with tempfile.TemporaryDirectory(dir=target.parent) as scratch:
        prepared, quantized = Path(scratch) / "prepared.onnx", Path(scratch) / "int8.onnx"
        quant_pre_process(str(fp32_model), str(prepared), skip_symbolic_shape=True)  # dynamic shapes: onnx's
        graph = onnx.load(str(prepared))
        quantize_static(
            str(prepared),
            str(quantized),
            _Calibration(calibration, image_size_px, graph.graph.input[0].name),  # type: ignore[arg-type]
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            reduce_range=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method=CalibrationMethod.MinMax,
            nodes_to_exclude=float_nodes([node.name for node in graph.graph.node]),
        )
        model = _on_pixel_blocks(_pixels_in(_without_decoding(onnx.load(str(quantized)))))
        entry = model.metadata_props.add()
        entry.key, entry.value = INT8_SOURCE_KEY, checkpoint_digest(checkpoint)
        onnx.save(model, str(quantized))
        quantized.replace(target)
    return target
