#!/usr/bin/env bash
# Trains the installation task's model (registry: installation-yolov3-tinyu): YOLOv3-tiny (Ultralytics yolov3-tinyu,
# from its architecture file, no downloaded weights) trained on synthetic views of three buildings' simulated
# sites (sim/inspection_data.py: components installed and not, look-alike distractors, varied pose and imaging).
# Each building's views are rendered with a seed of their own.
#
# Stage 1, from scratch: at 416 px in batches of 16 with one epoch of warm-up. Long on two CPU cores (about ten
# minutes an epoch of the 1440 train images beside another training). Its switches and outlets, 10 to 17 px
# across in those views (6 to 8 px at 416 px), are not learnt (AP50 0).
# Stage 2, fine-tuning stage 1's best weights (FROM) for FINE_TUNE_HOURS on CLOSE_UPS views of new sites of each
# building, rendered with seeds of their own: CLOSE_UP_SHARE of them face a switch, outlet, board or thermostat
# from where a mission's own goal and fine manoeuvre see it (0.35 to 2.4 m), the others are views as stage 1's
# (so doors and windows stay learnt; stage 1's 1,800 views beside them would make an epoch three times longer).
# STAGES=2 FROM=models/installation-yolov3-tinyu.pt goes on from the shipped stage 1. Not yet of use, so not run
# by default: 0.86 h (6 epochs, 2026-12-18) left switches and outlets at AP50 0 (only the sample flat has any: 95
# boxes of its 240 close-ups, most still 11-30 px tall at 640 x 480) and windows and boards a little worse.
# Stage 3, fine-tuning FROM (by default the shipped models/installation-yolov3-tinyu.pt) for STAGE3_HOURS on the
# sample flat's switches and outlets (the other buildings have none): FLAT_CLOSE_UPS views of the flat, a share
# FLAT_CLOSE_UP_SHARE of them aimed at a switch, outlet, board or thermostat (by CLOSE_UP_WEIGHTS) from 0.3 to
# 2.2 m from the camera (a mission's own goals see a switch from 0.33 m, an outlet from 1.83 m: 124 and 21 px
# tall at 640 x 480), beside ORDINARY views as stage 1's of duplex and IfcOpenHouse (so their doors, windows
# and boards stay learnt), every dataset rendered with a seed of its own. Not yet of use, so not run by default:
# 6 epochs (1.16 h, 2026-12-18, load 6-18) took switches 0 -> 0.60 and outlets 0 -> 0.14 AP50 on its 160 val
# views, but on stage 1's val split boards 0.995 -> 0.656 (doors 0.976 -> 0.942, windows 0.951 -> 0.922), and
# the flat's mission still misses its outlets (21 px at 640 x 480 from their goals): not shipped.
# Stage 4, stage 3 without its forgetting: fine-tuning FROM_STAGE4 (by default the shipped weights) for
# STAGE4_HOURS at a lower learning rate (AdamW at STAGE4_LR0, half of what Ultralytics' auto picks, a quarter
# epoch of warm-up) on STAGE4_AIMED views of the flat, FLAT_CLOSE_UP_SHARE of them aimed from 0.3 to 2.2 m at a
# switch, outlet, board or thermostat drawn by STAGE4_WEIGHTS (outlets most, the mission's misses), beside
# STAGE4_ORDINARY views as stage 1's of each of the three buildings, the flat included (its boards, doors and
# windows stay learnt), each dataset with a seed of its own (var/synth/stage4/, var/train-installation-stage4/).
# Not yet of use, so not run by default: 5 epochs (0.93 h, 2026-12-18 13:08-14:04, load 2.5-6) on 680 train views
# (320 aimed: 44 switch, 93 outlet boxes) took switches 0 -> 0.25 and outlets 0 -> 0 AP50 on its 170 val views
# (boards 0.86 -> 0.99), and on stage 1's val split kept doors (0.976 -> 0.988) and nearly windows (0.951 ->
# 0.934) but not boards (0.995 -> 0.955, 9 boxes); the flat's mission the same 32/42 right (its 8 outlets and 2
# switches missed): not shipped. The lower rate forgets less than stage 3 but learns the small items slower.
#
# Run it under nohup (`nohup nice -n 8 models/train-installation.sh &`), or where a GPU is lent. Stopped, a stage
# resumes from its last.pt (var/train-installation/installation/weights/, var/train-installation-close-ups/...)
# when started again. Copy stage 1's best.pt to models/installation-yolov3-tinyu.pt and fill the registry's
# checkpoint and card.
#
# Another architecture or schedule (models/compare-architectures.sh): ARCH (an Ultralytics architecture file,
# e.g. yolov8n), IMAGE_SIZE, BATCH, EPOCHS (that many epochs instead of HOURS), BUILDINGS (the datasets trained
# on, e.g. "sample-flat") and TRAIN_OUT (stage 1's output folder).
set -euo pipefail
cd "$(dirname "$0")/.."
export YOLO_OFFLINE=1
OUT=${OUT:-var/synth}
IMAGES=${IMAGES:-600}
HOURS=${HOURS:-1.6}
ARCH=${ARCH:-yolov3-tinyu}
IMAGE_SIZE=${IMAGE_SIZE:-416}
BATCH=${BATCH:-16}
EPOCHS=${EPOCHS:-}
BUILDINGS=${BUILDINGS:-"sample-flat duplex openhouse"}
TRAIN_OUT=${TRAIN_OUT:-var/train-installation}
STAGES=${STAGES:-1}
FROM=${FROM:-$TRAIN_OUT/installation/weights/best.pt}
CLOSE_UPS=${CLOSE_UPS:-300}
CLOSE_UP_SHARE=${CLOSE_UP_SHARE:-0.5}
FINE_TUNE_HOURS=${FINE_TUNE_HOURS:-0.85}
FLAT_CLOSE_UPS=${FLAT_CLOSE_UPS:-600}
FLAT_CLOSE_UP_SHARE=${FLAT_CLOSE_UP_SHARE:-0.8}
CLOSE_UP_WEIGHTS=${CLOSE_UP_WEIGHTS:-switch=3,outlet=3,board=1,thermostat=1}
ORDINARY=${ORDINARY:-120}
STAGE3_HOURS=${STAGE3_HOURS:-1.1}
STAGE4_AIMED=${STAGE4_AIMED:-400}
STAGE4_WEIGHTS=${STAGE4_WEIGHTS:-switch=2,outlet=4,board=1,thermostat=1}
STAGE4_ORDINARY=${STAGE4_ORDINARY:-150}
STAGE4_HOURS=${STAGE4_HOURS:-0.9}
STAGE4_LR0=${STAGE4_LR0:-0.0005}
PY=.venv/bin/python

declare -A IFC=(
  [sample-flat]=examples/sample-flat.ifc
  [duplex]=../shared/data/ifc/duplex.ifc
  [openhouse]=../shared/data/ifc/IfcOpenHouse_IFC4.ifc
)
declare -A SEED=([sample-flat]=1 [duplex]=2 [openhouse]=3)
declare -A CLOSE_UP_SEED=([sample-flat]=31 [duplex]=32 [openhouse]=33)
declare -A STAGE3_SEED=([sample-flat]=41 [duplex]=42 [openhouse]=43)
declare -A STAGE4_SEED=([sample-flat-aimed]=51 [sample-flat]=52 [duplex]=53 [openhouse]=54)
read -r -a names <<<"$BUILDINGS"

if [[ " $STAGES " == *" 1 "* ]]; then
  for name in "${names[@]}"; do
    if [ ! -f "$OUT/$name/data.yaml" ]; then
      $PY -m sim.inspection_data --out "$OUT/$name" --images "$IMAGES" --seed "${SEED[$name]}" --ifc "${IFC[$name]}"
    fi
  done
  # One data.yaml over the buildings' datasets.
  data="$OUT/installation-$(IFS=+; echo "${names[*]}").yaml"
  $PY -m sim.inspection_data --out "$data" --merge "${names[@]/#/$OUT/}"
  .venv/bin/insitu detect train --task installation --arch "$ARCH" --data "$data" --out "$TRAIN_OUT" \
    --hours "$HOURS" ${EPOCHS:+--epochs "$EPOCHS"} --image-size "$IMAGE_SIZE" --batch "$BATCH" --warmup-epochs 1
fi

if [[ " $STAGES " == *" 2 "* ]]; then
  for name in "${names[@]}"; do
    if [ ! -f "$OUT/$name-close-ups/data.yaml" ]; then
      $PY -m sim.inspection_data --out "$OUT/$name-close-ups" --images "$CLOSE_UPS" --seed "${CLOSE_UP_SEED[$name]}" \
        --ifc "${IFC[$name]}" --close-up-share "$CLOSE_UP_SHARE"
    fi
  done
  close_ups=("${names[@]/%/-close-ups}")
  $PY -m sim.inspection_data --out "$OUT/installation-close-ups.yaml" --merge "${close_ups[@]/#/$OUT/}"
  .venv/bin/insitu detect train --task installation --data "$OUT/installation-close-ups.yaml" --from "$FROM" \
    --out var/train-installation-close-ups --hours "$FINE_TUNE_HOURS" --image-size 416 --batch 16 --warmup-epochs 0.5
fi

if [[ " $STAGES " == *" 3 "* ]]; then
  stage3=("$OUT/sample-flat-aimed" "$OUT/duplex-ordinary" "$OUT/openhouse-ordinary")
  if [ ! -f "${stage3[0]}/data.yaml" ]; then
    $PY -m sim.inspection_data --out "${stage3[0]}" --images "$FLAT_CLOSE_UPS" --seed "${STAGE3_SEED[sample-flat]}" \
      --ifc "${IFC[sample-flat]}" --close-up-share "$FLAT_CLOSE_UP_SHARE" --close-up-weights "$CLOSE_UP_WEIGHTS" \
      --close-up-camera-m 0.3 2.2
  fi
  for name in duplex openhouse; do
    if [ ! -f "$OUT/$name-ordinary/data.yaml" ]; then
      $PY -m sim.inspection_data --out "$OUT/$name-ordinary" --images "$ORDINARY" --seed "${STAGE3_SEED[$name]}" \
        --ifc "${IFC[$name]}"
    fi
  done
  $PY -m sim.inspection_data --out "$OUT/installation-stage3.yaml" --merge "${stage3[@]}"
  .venv/bin/insitu detect train --task installation --data "$OUT/installation-stage3.yaml" \
    --from "${FROM_STAGE3:-models/installation-yolov3-tinyu.pt}" --out var/train-installation-stage3 \
    --hours "$STAGE3_HOURS" --image-size 416 --batch 16 --warmup-epochs 0.5
fi

if [[ " $STAGES " == *" 4 "* ]]; then
  stage4="$OUT/stage4"
  if [ ! -f "$stage4/sample-flat-aimed/data.yaml" ]; then
    $PY -m sim.inspection_data --out "$stage4/sample-flat-aimed" --images "$STAGE4_AIMED" \
      --seed "${STAGE4_SEED[sample-flat-aimed]}" --ifc "${IFC[sample-flat]}" --close-up-share "$FLAT_CLOSE_UP_SHARE" \
      --close-up-weights "$STAGE4_WEIGHTS" --close-up-camera-m 0.3 2.2
  fi
  for name in sample-flat duplex openhouse; do
    if [ ! -f "$stage4/$name/data.yaml" ]; then
      $PY -m sim.inspection_data --out "$stage4/$name" --images "$STAGE4_ORDINARY" --seed "${STAGE4_SEED[$name]}" \
        --ifc "${IFC[$name]}"
    fi
  done
  $PY -m sim.inspection_data --out "$OUT/installation-stage4.yaml" \
    --merge "$stage4/sample-flat-aimed" "$stage4/sample-flat" "$stage4/duplex" "$stage4/openhouse"
  .venv/bin/insitu detect train --task installation --data "$OUT/installation-stage4.yaml" \
    --from "${FROM_STAGE4:-models/installation-yolov3-tinyu.pt}" --out var/train-installation-stage4 \
    --hours "$STAGE4_HOURS" --image-size 416 --batch 16 --warmup-epochs 0.25 --lr0 "$STAGE4_LR0"
fi
