#!/usr/bin/env bash
# Reproduces models/wall-defects-yolov3-tinyu.pt: the wall defects task's YOLOv3-tiny (Ultralytics yolov3-tinyu,
# from its architecture file, no downloaded weights) trained on synthetic views of two buildings' simulated
# sites with cracks in their walls' plaster (sim/inspection_data.py --task wall_defects: most views face a
# crack from 0.4 to 1.6 m, the rest are the installation views with components and distractors unlabelled),
# at 320 px in batches of 16 with half an epoch of warm-up, which is what two shared CPU cores allow in the time.
# (At 224 px and views up to 3 m a 1.5-5 mm crack is a fifth of a pixel: 3 epochs learnt nothing.) Each building's views are rendered with
# their own seed; insitu sim inspect seeds its sites directly (seeds 0-2), which these datasets do not contain.
#
# Long on two CPU cores: run it under nohup (`nohup nice -n 12 models/train-wall-defects.sh &`). Stopped, it
# resumes from var/train-wall-defects/wall_defects/weights/last.pt when started again. STAGES picks the runs
# (default all three, as the shipped model had them; empty: only the views are rendered).
set -euo pipefail
cd "$(dirname "$0")/.."
export YOLO_OFFLINE=1
OUT=${OUT:-var/synth-cracks}
IMAGES=${IMAGES:-300}
HOURS=${HOURS:-1.3}
STAGES=${STAGES-"1 2 3"}
PY=.venv/bin/python

declare -A IFC=(
  [sample-flat]=examples/sample-flat.ifc
  [openhouse]=../shared/data/ifc/IfcOpenHouse_IFC4.ifc
)
declare -A SEED=([sample-flat]=11 [openhouse]=13)

for name in "${!IFC[@]}"; do
  if [ ! -f "$OUT/$name/data.yaml" ]; then
    $PY -m sim.inspection_data --task wall_defects --out "$OUT/$name" --images "$IMAGES" --seed "${SEED[$name]}" \
      --ifc "${IFC[$name]}"
  fi
done

# One data.yaml over the buildings' datasets.
names=("${!IFC[@]}")
$PY -m sim.inspection_data --out "$OUT/wall_defects.yaml" --merge "${names[@]/#/$OUT/}"

if [[ " $STAGES " == *" 1 "* ]]; then
  .venv/bin/insitu detect train --task wall_defects --data "$OUT/wall_defects.yaml" \
    --out var/train-wall-defects --hours "$HOURS" --image-size 320 --batch 16 --warmup-epochs 0.5
fi

# A second run from the first one's last weights, its learning rate ramped up again and down over its own time.
if [[ " $STAGES " == *" 2 "* ]]; then
  .venv/bin/insitu detect train --task wall_defects --data "$OUT/wall_defects.yaml" \
    --from var/train-wall-defects/wall_defects/weights/last.pt --out var/train-wall-defects-2 \
    --hours "${MORE_HOURS:-0.4}" --image-size 320 --batch 16 --warmup-epochs 0.5
fi

# A third, the same again from the second's best weights (0.6 h: 14 epochs at load 3-6, the best the 11th).
if [[ " $STAGES " == *" 3 "* ]]; then
  .venv/bin/insitu detect train --task wall_defects --data "$OUT/wall_defects.yaml" \
    --from "${THIRD_FROM:-var/train-wall-defects-2/wall_defects/weights/best.pt}" --out var/train-wall-defects-3 \
    --hours "${THIRD_HOURS:-0.6}" --image-size 320 --batch 16 --warmup-epochs 0.5
fi
