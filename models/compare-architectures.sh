#!/usr/bin/env bash
# The architecture comparison of bench/architectures.py: YOLOv8n (the PPE model's) and YOLOv3-tiny (the
# inspection tasks' default) trained from scratch alike, side by side, by models/train-installation.sh's stage 1:
# the same split (the sample flat's 600 synthetic views, 480 train and 120 val), image size, batch and number of
# epochs: 3 epochs at 320 px in batches of 8, what two CPU cores shared with other work allow (side by side
# there, 34 minutes for YOLOv8n and 49 for YOLOv3-tiny; 6 epochs would have taken 1.7 h). Then the benchmark:
# mAP50 and mAP50-95 on the val views, ms per image on 1 and 2 threads, parameters, checkpoint size.
#
#   nohup nice -n 8 models/compare-architectures.sh &    (stopped, each run resumes from its last.pt)
set -euo pipefail
cd "$(dirname "$0")/.."
ARCHS=${ARCHS:-"yolov8n yolov3-tinyu"}
EPOCHS=${EPOCHS:-3} IMAGE_SIZE=${IMAGE_SIZE:-320} BATCH=${BATCH:-8} BUILDINGS=${BUILDINGS:-sample-flat}
COMPARE_OUT=${COMPARE_OUT:-var/compare-installation}
export EPOCHS IMAGE_SIZE BATCH BUILDINGS STAGES=1

for arch in $ARCHS; do
  ARCH=$arch TRAIN_OUT="$COMPARE_OUT/$arch" models/train-installation.sh &
done
wait

# shellcheck disable=SC2086
.venv/bin/python -m bench.architectures --data "${OUT:-var/synth}/$BUILDINGS/data.yaml" --image-size "$IMAGE_SIZE" \
  --weights $(for arch in $ARCHS; do echo "$COMPARE_OUT/$arch/installation/weights/best.pt"; done)
