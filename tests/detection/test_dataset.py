"""The seeded split of the shared PPE dataset: the same every time, disjoint, 15 % held out."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from app.core.problems import InputError
from app.detection.dataset import SHARED_DATASET as DATASET
from app.detection.dataset import split, write_split

needs_dataset = pytest.mark.usefixtures("ppe_dataset")  # tests/detection/conftest.py


@needs_dataset
def test_split_is_seeded_disjoint_and_complete() -> None:
    first, again, other = split(DATASET), split(DATASET), split(DATASET, seed=1)
    assert first == again and first.val != other.val
    assert not set(first.train) & set(first.val)
    assert len(first.train) + len(first.val) == 1634 and len(first.val) == round(0.15 * 1634)
    assert first.names == {0: "helmet", 1: "no_helmet", 2: "no_wear", 3: "wear"}


@needs_dataset
def test_written_split_is_what_ultralytics_reads(tmp_path: Path) -> None:
    dataset = split(DATASET)
    config = yaml.safe_load(write_split(dataset, tmp_path).read_text())
    assert config["names"] == dataset.names and Path(config["path"]) == tmp_path.resolve()
    val = (tmp_path / config["val"]).read_text().splitlines()
    assert [Path(p).resolve() for p in val] == [p.resolve() for p in dataset.val]
    assert all(Path(p.replace("/images/", "/labels/")).with_suffix(".txt").is_file() for p in val[:20])
    # Ultralytics' labels.cache goes beside the labels folder it reads: here, not into the shared dataset.
    assert {Path(p.replace("/images/", "/labels/")).parent.with_suffix(".cache") for p in val} == {
        tmp_path.resolve() / "labels.cache"
    }
    write_split(dataset, tmp_path)  # written again over its own links
    assert (tmp_path / "labels").resolve() == (DATASET / "labels").resolve()


def test_a_folder_without_data_yaml_is_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"no data\.yaml"):
        split(tmp_path)
