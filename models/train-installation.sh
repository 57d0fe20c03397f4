#!/usr/bin/env bash
# Trains the installation task's model (registry: installation-yolov3-tinyu): YOLOv3-tiny (Ultralytics yolov3-tinyu,
# from its architecture file, no downloaded weights) trained on synthetic views of three buildings' simulated
# sites (sim/inspection_data.py: components installed and not, look-alike distractors, varied pose and imaging).
# Each building's views are rendered with a seed of their own.
#
# At 416 px in batches of 16 with one epoch of warm-up. Long on two CPU cores (about ten minutes an epoch of the
# 1440 train images beside another training): run it under nohup (`nohup models/train-installation.sh &`), or
# where a GPU is lent. Stopped, it
# resumes from var/train-installation/installation/weights/last.pt when started again. Copy best.pt to
# models/installation-yolov3-tinyu.pt and fill the registry's checkpoint and card.
set -euo pipefail
cd "$(dirname "$0")/.."
export YOLO_OFFLINE=1
OUT=${OUT:-var/synth}
IMAGES=${IMAGES:-600}
HOURS=${HOURS:-1.6}
PY=.venv/bin/python

declare -A IFC=(
  [sample-flat]=examples/sample-flat.ifc
  [duplex]=../shared/data/ifc/duplex.ifc
  [openhouse]=../shared/data/ifc/IfcOpenHouse_IFC4.ifc
)
declare -A SEED=([sample-flat]=1 [duplex]=2 [openhouse]=3)

for name in "${!IFC[@]}"; do
  if [ ! -f "$OUT/$name/data.yaml" ]; then
    $PY -m sim.inspection_data --out "$OUT/$name" --images "$IMAGES" --seed "${SEED[$name]}" --ifc "${IFC[$name]}"
  fi
done

# One data.yaml over the buildings' datasets.
names=("${!IFC[@]}")
$PY -m sim.inspection_data --out "$OUT/installation.yaml" --merge "${names[@]/#/$OUT/}"

.venv/bin/insitu detect train --task installation --data "$OUT/installation.yaml" \
  --out var/train-installation --hours "$HOURS" --batch 16 --warmup-epochs 1
