#!/usr/bin/env bash
# Trains the installation task's ROI model (registry: installation-roi-yolov3-tinyu): the second look at the
# regions where the BIM expects a switch, outlet or board (app/detection/roi.py), which the frame's model does not
# find (AP50 0: 6 to 26 px tall in its 416 px input).
# Its data: crops of synthetic views of the sample flat (the only shipped building with switches and outlets) as a
# mission crops them, a square 2.5 to 6 times the item's expected box around it, shifted up to 15 % of its side,
# resized to 224 px (sim/roi_data.py), installed items labelled, bare boxes and thermostats not; VIEWS views for
# each of two seeds (SEEDS), 80 % of them aimed at a small item from 0.3 to 2.5 m. The model starts from the
# installation model's weights (its backbone has learnt the renderer's walls; the head is made anew for three
# classes) and trains for HOURS at 224 px.
#
# Run it under nohup (`nohup nice -n 8 models/train-installation-roi.sh &`), or where a GPU is lent; stopped, it
# resumes from var/train-installation-roi/installation/weights/last.pt when started again. Copy its best.pt to
# models/installation-roi-yolov3-tinyu.pt and fill the registry's checkpoint and card.
set -euo pipefail
cd "$(dirname "$0")/.."
export YOLO_OFFLINE=1
OUT=${OUT:-var/synth/roi}
VIEWS=${VIEWS:-1000}
SEEDS=${SEEDS:-"61 62"}
HOURS=${HOURS:-0.85}
FROM=${FROM:-models/installation-yolov3-tinyu.pt}
PY=.venv/bin/python

read -r -a seeds <<<"$SEEDS"
for seed in "${seeds[@]}"; do
  if [ ! -f "$OUT/flat-$seed/data.yaml" ]; then
    $PY -m sim.roi_data --out "$OUT/flat-$seed" --images "$VIEWS" --seed "$seed" --close-up-share 0.8 &
  fi
done
wait
$PY -m sim.inspection_data --out "$OUT/installation-roi.yaml" --merge "${seeds[@]/#/$OUT/flat-}"
.venv/bin/insitu detect train --task installation --data "$OUT/installation-roi.yaml" --from "$FROM" \
  --out var/train-installation-roi --hours "$HOURS" --image-size 224 --batch 16 --warmup-epochs 0.5
