"""Training crops for the installation task's ROI model (``app.detection.roi``): the small components'
regions of the Scout camera's synthetic views, as a mission crops them around the BIM's expected boxes.

Each view of :class:`~sim.inspection_data.SyntheticViews` (ordinary views near goal points, and
``close_up_share`` of them aimed at a switch, outlet, board or thermostat from ``CAMERA_M``) gives one crop per
small item it shows, installed or not (a bare back box, a board's recess), and per thermostat (the look-alike
distractor): :func:`~app.detection.roi.region_around` its face's box, ``CONTEXT`` times its side (drawn per
crop) and shifted by up to ``SHIFT`` of the side (a believed pose's error moves the expected box), resized to
the ROI model's input. Labels are the installed components of the ROI classes inside the crop (at least
``MIN_INSIDE_SHARE`` of their box). Deterministic per seed; a site's crops are all train or all val, as its
views are. ``python -m sim.roi_data --out DIR --images N --seed S`` writes ``images/``, ``labels/`` and
``data.yaml``; ``N`` is the number of views (a view gives about two crops on the sample flat).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from app.bim.ifc import read_ifc
from app.detection.registry import load_registry
from app.detection.roi import region_around
from sim.inspection_data import (
    CLOSE_UP_KINDS,
    MIN_BOX_PX,
    MIN_VISIBLE_SHARE,
    SAMPLE_FLAT,
    SyntheticView,
    SyntheticViews,
    labels_of,
    synthetic_site,
    write_data_yaml,
    write_example,
)

CONTEXT = (2.5, 6.0)  # a crop's side over its item's larger side (uniform): app.detection.roi.CONTEXT within
SHIFT = 0.15  # the crop's centre moved up to this share of its side either way, both ways
MIN_INSIDE_SHARE = 0.6  # a labelled box cut by the crop's edge keeps at least this share of it, or is dropped
CAMERA_M = (0.3, 2.5)  # aimed views' distance from the camera to the item's wall
WEIGHTS = {"switch": 2.0, "outlet": 3.0, "board": 1.0, "thermostat": 1.0}  # aimed views' kinds


def crops_of(
    view: SyntheticView, classes: Sequence[str], size_px: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, list[tuple[int, tuple[float, ...]]]]]:
    """One ``size_px`` crop per small item or thermostat ``view`` shows enough of, with its labels."""
    height, width = view.image.shape[:2]
    labels = labels_of(view.views, classes)
    out = []
    for item in view.views:
        u0, v0, u1, v1 = item.box_px
        small = item.kind in CLOSE_UP_KINDS and min(u1 - u0, v1 - v0) >= MIN_BOX_PX
        if not small or item.visible_share < MIN_VISIBLE_SHARE:
            continue
        shift = (rng.uniform(-SHIFT, SHIFT), rng.uniform(-SHIFT, SHIFT))
        region = region_around(item.box_px, width, height, rng.uniform(*CONTEXT), shift)
        inside = []
        for class_id, box in labels:
            crop_box = np.array(region.to_crop(box, size_px))
            clipped = np.clip(crop_box, 0.0, size_px)
            area = np.prod(crop_box[2:] - crop_box[:2])
            if np.prod(np.clip(clipped[2:] - clipped[:2], 0.0, None)) >= MIN_INSIDE_SHARE * area:
                inside.append((class_id, tuple(float(c) for c in clipped)))
        out.append((region.crop(view.image, size_px), inside))
    return out


def write_roi_dataset(
    out_dir: Path,
    classes: Sequence[str],
    views: int,
    size_px: int,
    *,
    seed: int = 0,
    ifc: Path = SAMPLE_FLAT,
    close_up_share: float = 0.6,
) -> Path:
    """The crops of ``views`` synthetic views of ``ifc``'s first storey with components as a YOLO dataset
    under ``out_dir`` (JPEG quality 90); the path of its ``data.yaml``."""
    building = read_ifc(ifc, threads=1)
    storey = next(s.name for s in building.storeys if any(c.storey == s.name for c in building.components))
    source = SyntheticViews(
        synthetic_site(building, storey), classes, seed, close_up_share=close_up_share, close_up_weights=WEIGHTS,
        close_up_camera_m=CAMERA_M,
    )  # fmt: skip
    crops = 0
    for index in range(views):
        rng = np.random.default_rng([seed, index, 2])
        for k, (image, labels) in enumerate(crops_of(source.view(index), classes, size_px, rng)):
            write_example(out_dir, source.is_val(index), f"{seed:04d}-{index:06d}-{k}", image, labels)
            crops += 1
    made = {"ifc": str(ifc), "storey": storey, "seed": seed, "views": views, "crops": crops, "size_px": size_px}
    return write_data_yaml(out_dir, classes, made)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="dataset folder")
    parser.add_argument("--images", type=int, default=600, help="synthetic views to crop")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ifc", default=str(SAMPLE_FLAT))
    parser.add_argument("--close-up-share", type=float, default=0.6, help="share of views aimed at a small item")
    args = parser.parse_args(argv)
    model = load_registry().task("installation").roi_model
    assert model is not None, "the registry's installation task names no roi_model"
    data_yaml = write_roi_dataset(
        Path(args.out), model.classes, args.images, model.image_size_px, seed=args.seed, ifc=Path(args.ifc),
        close_up_share=args.close_up_share,
    )  # fmt: skip
    print(data_yaml)


if __name__ == "__main__":
    main()
