"""The detection worker's detector: a task's YOLO checkpoint exported to ONNX and run with ONNX Runtime, on
batches of frames (several robots' frames in one inference).

Preprocessing and non-maximum suppression are Ultralytics' own, rewritten in NumPy so that the worker needs no
torch: each frame is letterboxed to the model's image size as Ultralytics' ``predict`` does for one frame (the
longer side scaled to the size, the shorter padded with grey 114 to the next multiple of the stride, centred),
its best class kept per candidate box, boxes of the same class overlapping by more than the IoU threshold
suppressed (most confident first), and the boxes scaled back to the frame's pixels. The same frame gives the
same boxes as ``Detector`` (Ultralytics on the ``.pt``) within float rounding: tested on held-out images, and
``bench/detection.py`` measures both's mAP on the whole split.

A batch's frames are letterboxed each to its own shape and run together per shape (a robot's frames share
one), so a batch gives each frame what it would get alone. The export is Ultralytics' (``cached_export``:
dynamic batch and image shape), made once per checkpoint and kept in a cache folder, never downloaded. Where
the checkpoint has an INT8 model beside it (``app.detection.quantize``, shipped for the PPE model), that one
runs instead: the same mAP, its convolutions on 8-bit integers; it takes the letterboxed frames' BGR bytes as
they are (no float planes; a YOLOv8's in 2 x 2 blocks, ``pixel_blocks``), it ends at the head's last
convolutions, and the boxes are decoded here (``decode_head``), for the candidates above the threshold only.
Not thread-safe: keep one per thread (or process).
"""

from __future__ import annotations

import ast
import hashlib
import os
import shutil
import tempfile
from collections.abc import Collection, Sequence
from pathlib import Path

import cv2
import numpy as np

from app.core.problems import InputError
from app.detection.detector import IMAGE_SIZE_PX, MIN_CONFIDENCE, SHIPPED_WEIGHTS, Box
from app.vision.pipeline import decode_image

EXPORT_CACHE = Path(__file__).resolve().parents[2] / "var" / "onnx"
STRIDE = 32  # the YOLO models' largest stride: a letterboxed side is a multiple of it
PADDING_GREY = 114
IOU_THRESHOLD = 0.7  # Ultralytics predict's default
MAX_DETECTIONS = 300
MAX_CANDIDATES = 30000  # boxes kept for NMS, the most confident first
CLASS_OFFSET_PX = 7680  # boxes of different classes moved apart so that NMS never compares them
INT8_SUFFIX = "-int8.onnx"
INT8_SOURCE_KEY = "int8_of_checkpoint_sha256"  # an INT8 model's metadata: the hash of the checkpoint it came from


def letterbox(bgr: np.ndarray, image_size_px: int, stride: int = STRIDE) -> np.ndarray:
    """``bgr`` scaled so that its longer side is ``image_size_px`` and padded (centred, grey) to a multiple of
    ``stride``: Ultralytics' ``LetterBox(auto=True)``, what its ``predict`` feeds a model for one frame."""
    height, width = bgr.shape[:2]
    gain = min(image_size_px / height, image_size_px / width)
    new_w, new_h = max(round(width * gain), 1), max(round(height * gain), 1)
    pad_w, pad_h = (image_size_px - new_w) % stride / 2, (image_size_px - new_h) % stride / 2
    if (new_w, new_h) != (width, height):
        bgr = cv2.resize(bgr, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    top, bottom, left, right = round(pad_h - 0.1), round(pad_h + 0.1), round(pad_w - 0.1), round(pad_w + 0.1)
    return cv2.copyMakeBorder(bgr, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(PADDING_GREY,) * 3)


def to_model_input(letterboxed: Sequence[np.ndarray]) -> np.ndarray:
    """Letterboxed BGR frames of one shape as the model's input: (batch, RGB, height, width), 0 to 1."""
    batch = np.stack(letterboxed)[..., ::-1].transpose(0, 3, 1, 2)
    return np.ascontiguousarray(batch, dtype=np.float32) / 255.0


def pixel_blocks(letterboxed: Sequence[np.ndarray]) -> np.ndarray:
    """Letterboxed BGR frames of one shape (even sides) as the INT8 model of a YOLOv8 reads them
    (``app.detection.quantize``): each 2 x 2 block of pixels as 12 channels, (batch, height/2, width/2, 12: top-left,
    top-right, bottom-left, bottom-right pixel, BGR each)."""
    height, width = letterboxed[0].shape[:2]
    rows = [frame.reshape(height // 2, 2, width // 2, 6) for frame in letterboxed]  # pixel pairs, by row pairs
    return np.stack([cv2.merge([pairs[:, 0], pairs[:, 1]]) for pairs in rows])


def scale_boxes(boxes: np.ndarray, input_hw: tuple[int, int], frame_hw: tuple[int, int]) -> np.ndarray:
    """Boxes (x1 y1 x2 y2) in the letterboxed input's pixels as boxes in the frame's, clipped to it."""
    gain = min(input_hw[0] / frame_hw[0], input_hw[1] / frame_hw[1])
    new_h, new_w = (max(round(side * gain), 1) for side in frame_hw)
    pad_x, pad_y = round((input_hw[1] - new_w) / 2 - 0.1), round((input_hw[0] - new_h) / 2 - 0.1)
    gain_x, gain_y = new_w / frame_hw[1], new_h / frame_hw[0]
    scaled = (boxes - [pad_x, pad_y, pad_x, pad_y]) / [gain_x, gain_y, gain_x, gain_y]
    return np.clip(scaled, 0, [frame_hw[1], frame_hw[0], frame_hw[1], frame_hw[0]])


def _suppress(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Indices of the boxes kept by greedy NMS, most confident first (torchvision's ``nms``)."""
    order = np.argsort(-scores, kind="stable")
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    keep = []
    while order.size:
        best, rest = order[0], order[1:]
        keep.append(best)
        top_left = np.maximum(boxes[best, :2], boxes[rest, :2])
        bottom_right = np.minimum(boxes[best, 2:], boxes[rest, 2:])
        inter = np.clip(bottom_right - top_left, 0, None).prod(axis=1)
        order = rest[inter / (areas[best] + areas[rest] - inter) <= iou_threshold]
    return np.array(keep, dtype=int)


def non_max_suppression(
    prediction: np.ndarray,
    min_confidence: float,
    class_ids: Collection[int] | None = None,
    iou_threshold: float = IOU_THRESHOLD,
    max_detections: int = MAX_DETECTIONS,
) -> np.ndarray:
    """One frame's raw YOLO output (4 + classes, candidates: centre x y, width, height, class scores) as its
    boxes (x1 y1 x2 y2, confidence, class id), most confident first: Ultralytics' ``non_max_suppression`` with
    its predict defaults (best class per candidate, class-aware, no class-agnostic merging)."""
    candidates = prediction.T
    scores = candidates[:, 4:]
    confidence, class_id = scores.max(axis=1), scores.argmax(axis=1)
    keep = confidence > min_confidence
    if class_ids is not None:
        keep &= np.isin(class_id, list(class_ids))
    centre, size = candidates[keep, :2], candidates[keep, 2:4]
    boxes = np.concatenate([centre - size / 2, centre + size / 2], axis=1)
    confidence, class_id = confidence[keep], class_id[keep]
    if len(confidence) > MAX_CANDIDATES:
        top = np.argsort(-confidence, kind="stable")[:MAX_CANDIDATES]
        boxes, confidence, class_id = boxes[top], confidence[top], class_id[top]
    kept = _suppress(boxes + class_id[:, None] * CLASS_OFFSET_PX, confidence, iou_threshold)[:max_detections]
    return np.concatenate([boxes[kept], confidence[kept, None], class_id[kept, None]], axis=1)


def checkpoint_digest(weights: Path) -> str:
    """The first 16 hex digits of the checkpoint's SHA-256: what its exports are known by."""
    return hashlib.sha256(weights.read_bytes()).hexdigest()[:16]


def int8_path(checkpoint: Path) -> Path:
    """Where the INT8 model of ``checkpoint`` lies (``app.detection.quantize``): beside it, ``NAME-int8.onnx``."""
    return checkpoint.with_name(checkpoint.stem + INT8_SUFFIX)


def decode_head(outputs: Sequence[np.ndarray], input_hw: tuple[int, int], min_confidence: float) -> np.ndarray:
    """One frame's raw detection-head outputs (per level, finest first: box side distributions (4 x 16 bins,
    h, w), class logits (classes, h, w)) as the candidates above ``min_confidence``, in the export's output form
    (4 + classes, candidates: centre x y, width, height, class scores): Ultralytics' ``Detect`` decoding (sigmoid
    scores, each side the expectation of its softmaxed bins, anchors at the cells' centres, times the level's
    stride), each level's candidates in the export's order, the boxes decoded for those candidates only."""
    levels = []
    for distributions, logits in zip(outputs[::2], outputs[1::2], strict=True):
        classes, height, width = logits.shape
        scores = 1.0 / (1.0 + np.exp(-logits.reshape(classes, -1)))
        kept = np.flatnonzero(scores.max(axis=0) > min_confidence)
        bins = distributions.reshape(4, -1, height * width)[:, :, kept]
        weights = np.exp(bins - bins.max(axis=1, keepdims=True))
        sides = (weights * np.arange(bins.shape[1], dtype=np.float32)[:, None]).sum(axis=1) / weights.sum(axis=1)
        rows, columns = np.divmod(kept, width)
        anchor = np.stack([columns, rows]).astype(np.float32) + 0.5
        top_left, bottom_right = anchor - sides[:2], anchor + sides[2:]
        stride = input_hw[0] / height
        centre, size = (top_left + bottom_right) / 2 * stride, (bottom_right - top_left) * stride
        levels.append(np.concatenate([centre, size, scores[:, kept]]))
    return np.concatenate(levels, axis=1)


def cached_export(weights: Path, image_size_px: int, cache_dir: Path | None = None) -> Path:
    """The ONNX export of the Ultralytics checkpoint ``weights`` at ``image_size_px`` (dynamic batch and image
    shape), made once by Ultralytics' exporter and kept under ``cache_dir`` (default ``var/onnx``) by the
    checkpoint's content hash (a checkpoint replaced under the same name is exported afresh, copies of one
    share its export). Nothing is
    downloaded."""
    cache_dir = cache_dir or EXPORT_CACHE
    if not weights.is_file():
        raise InputError.at("Invalid detector", f"no weights at {weights}", "weights")
    target = cache_dir / f"yolo-{checkpoint_digest(weights)}-{image_size_px}.onnx"  # copies of one checkpoint share it
    if target.is_file():
        return target
    os.environ.setdefault("YOLO_OFFLINE", "1")
    from ultralytics import YOLO

    cache_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache_dir) as scratch:  # Ultralytics writes the export beside the .pt
        copy = Path(scratch) / weights.name
        shutil.copyfile(weights, copy)
        try:
            exported = YOLO(str(copy), task="detect").export(
                format="onnx", imgsz=image_size_px, dynamic=True, device="cpu", verbose=False
            )
        except Exception as exc:  # torch's unpickling or the exporter: each raises its own kind
            raise InputError.at("Invalid detector", f"{weights} cannot be exported: {exc}", "weights") from exc
        os.replace(exported, target)  # whole or not at all: a crash mid-export leaves no half file
    return target


def _quantized_from(model: Path) -> str | None:
    """The content hash of the checkpoint the INT8 ONNX ``model`` was quantized from (None: not an INT8 model)."""
    import onnx

    metadata = {p.key: p.value for p in onnx.load(str(model), load_external_data=False).metadata_props}
    return metadata.get(INT8_SOURCE_KEY)


def runnable_model(weights: Path, image_size_px: int, int8: bool = True, cache_dir: Path | None = None) -> Path:
    """The ONNX model run for ``weights``: an ONNX file as it is; for an Ultralytics ``.pt``, with ``int8`` its
    INT8 model when one lies beside it and was quantized from this very checkpoint (``insitu detect export
    --int8``), else its float export (``cached_export``)."""
    if weights.suffix != ".pt":
        return weights
    quantized = int8_path(weights)
    if int8 and weights.is_file() and quantized.is_file() and _quantized_from(quantized) == checkpoint_digest(weights):
        return quantized
    return cached_export(weights, image_size_px, cache_dir)


class OnnxDetector:
    """A YOLO detector from an ONNX export (``model``, by default the shipped PPE model's; for an Ultralytics
    ``.pt``, its INT8 model where one was made from it and ``int8`` is on, else its float export, made once and
    cached) run by ONNX Runtime on ``threads`` threads, with its confidence threshold, reporting only
    ``classes`` when given. The INT8 model's boxes are the float model's within quantization error (same mAP
    on the held-out split: ``bench/detection.py``); the float model's are Ultralytics' within rounding."""

    def __init__(
        self,
        model: Path = SHIPPED_WEIGHTS,
        min_confidence: float = MIN_CONFIDENCE,
        image_size_px: int = IMAGE_SIZE_PX,
        classes: Collection[str] | None = None,
        threads: int = 1,
        cache_dir: Path | None = None,
        int8: bool = True,
    ) -> None:
        if not 0.0 < min_confidence < 1.0:
            raise InputError.at("Invalid detector", "must be between 0 and 1", "min_confidence")
        model = runnable_model(model, image_size_px, int8, cache_dir)
        if not model.is_file():
            raise InputError.at("Invalid detector", f"no ONNX model at {model}", "weights")
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")  # shared cores: sleep, not spin
        try:
            self.session = onnxruntime.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])
            metadata = self.session.get_modelmeta().custom_metadata_map
            self.names: dict[int, str] = {int(k): str(v) for k, v in ast.literal_eval(metadata["names"]).items()}
        except Exception as exc:  # ONNX Runtime's parser raises its own kinds; no names: not a YOLO export
            raise InputError.at(
                "Invalid detector", f"{model} is not a readable YOLO ONNX export: {exc}", "weights"
            ) from exc
        self.model = model
        self.input_name = self.session.get_inputs()[0].name
        self.raw_head = len(self.session.get_outputs()) > 1  # the INT8 model ends at the head's last convolutions
        # How the model reads a frame: float RGB planes (the export), its BGR pixels or 2 x 2 blocks of them (INT8).
        pixels, channels = self.session.get_inputs()[0].type == "tensor(uint8)", self.session.get_inputs()[0].shape[-1]
        self.reads = pixel_blocks if pixels and channels == 12 else np.stack if pixels else to_model_input
        self.class_ids = None if classes is None else [i for i, name in self.names.items() if name in set(classes)]
        self.min_confidence = min_confidence
        self.image_size_px = image_size_px

    def detect(self, image: bytes | np.ndarray) -> list[Box]:
        """Every object found in ``image`` at or above the confidence threshold, most confident first."""
        return self.detect_batch([decode_image(image, gray=False)])[0]

    def detect_batch(self, frames: Sequence[np.ndarray]) -> list[list[Box]]:
        """Each decoded frame's objects (as :meth:`detect` finds them), frames of one letterboxed shape run in
        one inference."""
        letterboxed = [letterbox(frame, self.image_size_px) for frame in frames]
        found: list[list[Box]] = [[] for _ in frames]
        for shape in {image.shape for image in letterboxed}:
            indices = [i for i, image in enumerate(letterboxed) if image.shape == shape]
            batch = self.reads([letterboxed[i] for i in indices])
            outputs = self.session.run(None, {self.input_name: batch})
            for k, i in enumerate(indices):
                if self.raw_head:
                    prediction = decode_head([output[k] for output in outputs], shape[:2], self.min_confidence)
                else:
                    prediction = outputs[0][k]
                found[i] = self._boxes(prediction, shape[:2], frames[i].shape[:2])
        return found

    def _boxes(self, prediction: np.ndarray, input_hw: tuple[int, int], frame_hw: tuple[int, int]) -> list[Box]:
        kept = non_max_suppression(prediction, self.min_confidence, self.class_ids)
        corners = scale_boxes(kept[:, :4], input_hw, frame_hw)
        return [
            Box(self.names[int(c)], round(float(p), 4), tuple(round(float(v), 1) for v in xyxy))  # type: ignore[arg-type]
            for xyxy, p, c in zip(corners.tolist(), kept[:, 4].tolist(), kept[:, 5].tolist(), strict=True)
        ]
