# The inspection tasks of the second paper (Ilyas et al., 2021) and the detector each one runs.
#
# `models`: trained (or to be trained) detectors. `checkpoint` is an Ultralytics `.pt` or its ONNX export,
# relative to this folder (or absolute); null while the model has no trained weights. `classes` are the
# checkpoint's class names in id order (a checkpoint whose names differ is refused at load). `card` tells how
# the weights were made and what they reached on their validation split (null when untrained).
# `tasks`: each of the paper's six tasks, the model it runs (several tasks may share one), the model classes
# it reports (all of them when left out) and its confidence threshold.
#
# Drop in your own Ultralytics checkpoint: add a model with its `checkpoint`, `architecture`, `classes`,
# `image_size_px`, and point a task's `model` at it (`insitu detect tasks` shows whether it loads).
models:
  ppe-yolov8n:
    checkpoint: ppe-yolov8n.pt
    architecture: yolov8n
    image_size_px: 480
    classes: [helmet, no_helmet, no_wear, wear]
    # models/train-ppe.sh: 21 epochs from scratch at 320 px (0.9 h), then 5 fine-tuning epochs at 480 px (0.8 h).
    # The detect worker runs its INT8 model beside it, ppe-yolov8n-int8.onnx (models/quantize-ppe.sh, `insitu
    # detect export --task ppe --format onnx --int8`): mAP50 / mAP50-95 0.507 / 0.255 on the val split scored as
    # bench/detection.py scores the worker, against 0.508 / 0.254 for the float export and Ultralytics' predict.
    card:
      data: ../shared/data/ppe-hardhat-workwear (1634 images, 15 % held out by file)
      split_seed: 0
      epochs: 26
      training_hours: 1.7
      machine: 2 CPU cores, no GPU
      mAP50: 0.531
      mAP50_95: 0.260
  # models/train-installation.sh: 600 synthetic views of each of three buildings' simulated sites. Per class on
  # its 360 val views (AP50 / AP50-95): door 0.994 / 0.868, window 0.961 / 0.824, board 0.995 / 0.631, switch and
  # outlet 0 / 0: switches and outlets, 10 to 17 px across in these views (6 to 8 px at 416 px) and 140 of the
  # 1,315 training boxes, are not learnt in 7 epochs; the model does not find them. Its ROI model (below) does.
  installation-yolov3-tinyu:
    checkpoint: installation-yolov3-tinyu.pt
    architecture: yolov3-tinyu
    image_size_px: 416
    classes: [door, window, switch, outlet, board]
    card:
      data: synthetic views (sim/inspection_data.py) of examples/sample-flat.ifc, duplex.ifc, IfcOpenHouse_IFC4.ifc, 600 each (seeds 1, 2, 3), every fifth site held out
      split_seed: 1
      epochs: 7
      training_hours: 1.62
      machine: 2 CPU cores, no GPU (beside the PPE fine-tuning for its first 0.6 h)
      mAP50: 0.59
      mAP50_95: 0.465
  # The installation task's second look (app/detection/roi.py): crops around where the BIM expects each switch,
  # outlet or board of a goal, resized to 224 px. models/train-installation-roi.sh: from the installation model's weights
  # (its head made anew for three classes), 11 epochs at 224 px in 0.86 h. Per class on its 389 val crops
  # (AP50 / AP50-95): switch 0.987 / 0.851, outlet 0.994 / 0.811, board 0.995 / 0.829.
  installation-roi-yolov3-tinyu:
    checkpoint: installation-roi-yolov3-tinyu.pt
    architecture: yolov3-tinyu
    image_size_px: 224
    classes: [switch, outlet, board]
    card:
      data: crops (sim/roi_data.py) of 1,000 synthetic views of examples/sample-flat.ifc for each of seeds 61 and 62, 80 % of them aimed at a small item (1,558 train, 392 val crops), every fifth site held out
      split_seed: 61
      epochs: 11
      training_hours: 0.86
      machine: 2 CPU cores, no GPU (beside mission runs for most of it)
      mAP50: 0.992
      mAP50_95: 0.830
  materials-yolov3-tinyu:
    checkpoint: null
    architecture: yolov3-tinyu
    image_size_px: 416
    classes: [block, brick, tile, plasterboard, pipe]
    card: null
  module-gap-yolov3-tinyu:
    checkpoint: null
    architecture: yolov3-tinyu
    image_size_px: 416
    classes: [module_gap]
    card: null
  # Wall cracks: models/train-wall-defects.sh, 300 synthetic views of each of two buildings' simulated sites with
  # 3 to 8 cracks in their walls' plaster (70 % of the views facing a crack from 0.4 to 1.6 m), 320 px: 8 epochs
  # (1.3 h, the machine shared with four engineers' work), 10 more from those weights (0.4 h, quiet; mAP50 0.361)
  # and 14 more from those (0.6 h, load 3-6), the best at the third run's 11th: precision 0.57, recall 0.54 on its
  # 120 val views (0.37 and 0.47 before the third run).
  wall-defects-yolov3-tinyu:
    checkpoint: wall-defects-yolov3-tinyu.pt
    architecture: yolov3-tinyu
    image_size_px: 320
    classes: [wall_crack]
    card:
      data: synthetic views (sim/inspection_data.py --task wall_defects) of examples/sample-flat.ifc and IfcOpenHouse_IFC4.ifc, 300 each (seeds 11, 13), every fifth site held out
      split_seed: 11
      epochs: 32
      training_hours: 2.3
      machine: 2 CPU cores, no GPU
      mAP50: 0.580
      mAP50_95: 0.227
  tile-defects-yolov3-tinyu:
    checkpoint: null
    architecture: yolov3-tinyu
    image_size_px: 416
    classes: [tile_crack, tile_missing]
    card: null

tasks:
  installation:
    model: installation-yolov3-tinyu
    min_confidence: 0.25
    roi_model: installation-roi-yolov3-tinyu
  materials:
    model: materials-yolov3-tinyu
    min_confidence: 0.25
  module_gap:
    model: module-gap-yolov3-tinyu
    min_confidence: 0.25
  wall_defects:
    model: wall-defects-yolov3-tinyu
    min_confidence: 0.25
  tile_defects:
    model: tile-defects-yolov3-tinyu
    min_confidence: 0.25
  ppe:
    model: ppe-yolov8n
    min_confidence: 0.25
