"""The worker-PPE dataset (YOLO format, ``../shared/data/ppe-hardhat-workwear``) split by file, seeded.

The shared folder holds one ``images/`` and one ``labels/`` folder and no split; training and evaluation
need the same split every time, so it is drawn here from the sorted file names with a fixed seed and
written as two lists of image paths plus a ``data.yaml`` that Ultralytics reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from app.core.problems import InputError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
SHARED_DATASET = Path(__file__).resolve().parents[3] / "shared" / "data" / "ppe-hardhat-workwear"
VAL_FRACTION = 0.15
SEED = 0


@dataclass(frozen=True)
class Split:
    names: dict[int, str]
    train: list[Path]
    val: list[Path]


def split(dataset_dir: Path, val_fraction: float = VAL_FRACTION, seed: int = SEED) -> Split:
    """The dataset's images split into train and val (a ``val_fraction`` of them), the same for a seed."""
    config_path = dataset_dir / "data.yaml"
    if not config_path.is_file():
        raise InputError.at("Invalid dataset", f"no data.yaml in {dataset_dir}", "dataset_dir")
    names = {int(k): str(v) for k, v in yaml.safe_load(config_path.read_text())["names"].items()}
    images = sorted(p for p in (dataset_dir / "images").iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if len(images) < 2:
        raise InputError.at("Invalid dataset", "fewer than two images", "dataset_dir")
    order = np.random.default_rng(seed).permutation(len(images))
    n_val = max(1, round(val_fraction * len(images)))
    val = sorted(images[i] for i in order[:n_val])
    train = sorted(images[i] for i in order[n_val:])
    return Split(names, train, val)


def write_split(dataset: Split, out_dir: Path) -> Path:
    """``train.txt``, ``val.txt`` and ``data.yaml`` for Ultralytics under ``out_dir``; the yaml's path.

    The lists name each image through ``out_dir/images``, a link to the dataset's images, beside
    ``out_dir/labels``, one to its labels: Ultralytics writes its ``labels.cache`` beside the labels folder it
    reads, so into ``out_dir``, never into the dataset (the shared one is read-only data)."""
    folders = {p.parent.resolve() for p in dataset.train + dataset.val}
    if len(folders) != 1:
        raise ValueError(f"a split's images lie in one folder, not {len(folders)}")
    (images,) = folders
    out_dir = out_dir.resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    for link, target in ((out_dir / "images", images), (out_dir / "labels", images.parent / "labels")):
        if link.is_symlink():
            link.unlink()
        link.symlink_to(target, target_is_directory=True)
    for name, paths in (("train", dataset.train), ("val", dataset.val)):
        (out_dir / f"{name}.txt").write_text("".join(f"{out_dir / 'images' / p.name}\n" for p in paths))
    config = {
        "path": str(out_dir),
        "train": "train.txt",
        "val": "val.txt",
        "names": dataset.names,
    }
    config_path = out_dir / "data.yaml"
    config_path.write_text(yaml.safe_dump(config, sort_keys=False))
    return config_path


def labelled_boxes(image: Path, width: int, height: int) -> list[tuple[int, np.ndarray]]:
    """(class id, x1 y1 x2 y2 in pixels) of each object in ``image``'s YOLO label file (``labels/`` beside
    ``images/``): a row is a box (centre, size) or a polygon (x y pairs), the latter's bounding box as
    Ultralytics takes it. An image without a label file has no objects."""
    label_file = image.parent.parent / "labels" / f"{image.stem}.txt"
    if not label_file.is_file():
        return []
    boxes = []
    for line in label_file.read_text().splitlines():
        if not line.strip():
            continue
        c, *values = line.split()
        v = np.array(values, dtype=float)
        if len(v) == 4:
            x, y, w, h = v
            corners = np.array([x - w / 2, y - h / 2, x + w / 2, y + h / 2])
        else:
            points = v.reshape(-1, 2)
            corners = np.concatenate([points.min(axis=0), points.max(axis=0)])
        boxes.append((int(c), corners * [width, height, width, height]))
    return boxes
