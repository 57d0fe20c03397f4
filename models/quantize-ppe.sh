#!/usr/bin/env bash
# Reproduces models/ppe-yolov8n-int8.onnx, the INT8 model the detect worker runs for models/ppe-yolov8n.pt
# (app/detection/quantize.py): the checkpoint's ONNX export (var/onnx) quantized statically by ONNX Runtime,
# QDQ, weights per channel on 7 bits, activations on 8, calibrated (min-max) on 100 images of the training
# split of ../shared/data/ppe-hardhat-workwear (seeded, never the val images), the detection head's last
# convolutions and box decoding in float. About a minute on one CPU core; the same checkpoint and ONNX Runtime
# give the same file. Rerun it whenever models/ppe-yolov8n.pt changes: until then the worker runs the new
# checkpoint's float export (the INT8 model records the hash of the checkpoint it came from).
set -euo pipefail
cd "$(dirname "$0")/.."
export YOLO_OFFLINE=1
.venv/bin/insitu detect export --task ppe --format onnx --int8
