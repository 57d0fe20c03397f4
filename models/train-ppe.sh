#!/usr/bin/env bash
# Reproduces models/ppe-yolov8n.pt: the worker-PPE task's YOLOv8n (Ultralytics, from its architecture file, no
# downloaded weights) on the seeded split of ../shared/data/ppe-hardhat-workwear (app/detection/dataset.py:
# 15 % of the files held out, seed 0). Two runs on two CPU cores, no GPU: 0.9 h from scratch at 320 px (21
# epochs, mAP50 0.429 at 320 px), then 0.8 h fine-tuning those weights at 480 px in batches of 16 with half an
# epoch of warm-up (5 epochs, mAP50 0.531 at 480 px; the first weights alone give 0.49 at 480 px).
#
# Long: run it under nohup (`nohup models/train-ppe.sh &`). Stopped, each run resumes from its last.pt.
# Copy var/train-ppe-480/ppe/weights/best.pt to models/ppe-yolov8n.pt and fill the registry's card.
set -euo pipefail
cd "$(dirname "$0")/.."
export YOLO_OFFLINE=1
INSITU=.venv/bin/insitu

$INSITU detect train --task ppe --image-size 320 --hours "${SCRATCH_HOURS:-0.9}" --out var/train-ppe
$INSITU detect train --task ppe --from var/train-ppe/ppe/weights/best.pt --image-size 480 --batch 16 \
  --warmup-epochs 0.5 --hours "${FINE_TUNE_HOURS:-0.8}" --out var/train-ppe-480
