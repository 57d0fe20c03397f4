"""The task registry: the shipped one lists the paper's six tasks, a broken entry is named by task and field,
each way a checkpoint can be unusable is refused with its own message while the other tasks still load, and a
user's own Ultralytics checkpoint (built here from the architecture file Ultralytics ships) is dropped in by
editing the registry, evaluated and exported to ONNX without anything downloaded."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from app.cli import main
from app.core.problems import InputError
from app.detection.dataset import split
from app.detection.detector import SHIPPED_WEIGHTS
from app.detection.registry import TASKS, load_registry, load_task_detector
from tests.detection.test_dataset import DATASET, needs_dataset

PPE_CLASSES = ["helmet", "no_helmet", "no_wear", "wear"]
OWN_CLASSES = ["door", "window"]


@pytest.fixture(autouse=True)
def no_downloads(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any download Ultralytics tries (weights, fonts, requirements) fails the test."""
    import ultralytics.utils.downloads as downloads

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"Ultralytics tried to download: {args} {kwargs}")

    monkeypatch.setattr(downloads, "safe_download", refuse)


@pytest.fixture(scope="module")
def own_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A user's YOLOv8n checkpoint of two classes, untrained: built from Ultralytics' shipped yaml, saved."""
    from ultralytics import YOLO

    model = YOLO("yolov8n.yaml")
    from ultralytics.nn.tasks import DetectionModel

    model.model = DetectionModel("yolov8n.yaml", nc=len(OWN_CLASSES), verbose=False)
    model.model.names = dict(enumerate(OWN_CLASSES))
    path = tmp_path_factory.mktemp("own") / "own.pt"
    model.save(path)
    return path


def registry_file(folder: Path, models: dict, tasks: dict) -> Path:
    """A registry with ``models`` and ``tasks``, every other task of the paper on an untrained model."""
    untrained = {"checkpoint": None, "architecture": "yolov3-tinyu", "image_size_px": 64, "classes": ["x"]}
    source = {
        "models": {"untrained": untrained, **models},
        "tasks": {**{t: {"model": "untrained", "min_confidence": 0.25} for t in TASKS}, **tasks},
    }
    path = folder / "registry.yaml"
    path.write_text(yaml.safe_dump(source))
    return path


def model_entry(checkpoint: Path | str, classes: list[str], size: int = 320) -> dict:
    return {"checkpoint": str(checkpoint), "architecture": "yolov8n", "image_size_px": size, "classes": classes}


def test_the_shipped_registry_lists_the_six_tasks_and_ppe_runs() -> None:
    registry = load_registry()
    assert set(registry.tasks) == set(TASKS)
    ppe = registry.task("ppe")
    assert ppe.model.checkpoint == SHIPPED_WEIGHTS and ppe.classes == tuple(PPE_CLASSES)
    assert ppe.model.card is not None and ppe.model.card.mAP50 == 0.531 and ppe.model.card.epochs == 26
    # Wall and tile defects: one model each (wall cracks are trained on the simulated site, tiles are not).
    walls, tiles = registry.task("wall_defects"), registry.task("tile_defects")
    assert walls.classes == ("wall_crack",) and tiles.classes == ("tile_crack", "tile_missing")
    assert walls.model is not tiles.model and not tiles.has_weights
    trained = [t for t in TASKS if registry.task(t).has_weights]
    assert {"ppe", "installation", "wall_defects"} <= set(trained) and {
        "materials",
        "module_gap",
        "tile_defects",
    }.isdisjoint(trained)
    for task in trained:  # shipped weights come with their card and lie in models/, under 25 MB
        model = registry.task(task).model
        assert model.card is not None and model.checkpoint.stat().st_size < 25e6
    assert registry.task("installation").model.architecture == "yolov3-tinyu"
    detector = load_task_detector("ppe", registry)
    assert detector.detect(np.full((240, 320, 3), 128, np.uint8)) == []
    assert detector.min_confidence == 0.25 and detector.image_size_px == 480


def test_a_task_without_weights_is_refused_by_name() -> None:
    registry = load_registry()
    untrained = [t for t in TASKS if not registry.task(t).has_weights]
    assert {"materials", "module_gap", "tile_defects"} <= set(untrained)
    for task in untrained:
        with pytest.raises(InputError, match=f"the {task} task's model .* has no trained weights") as refused:
            load_task_detector(task)
        assert refused.value.problems[0].loc == ("tasks", task, "model")


def test_problems_name_the_task_and_the_field(tmp_path: Path) -> None:
    bad = model_entry("own.pt", ["a", "a"], size=100)
    bad["card"] = {"data": "d", "split_seed": 0, "epochs": "many", "training_hours": 1, "machine": "m", "mAP50": 2}
    path = registry_file(
        tmp_path,
        {"bad": bad, "weights": model_entry("w.pth", ["a"])},
        {"ppe": {"model": "bad", "min_confidence": 1.5}, "materials": {"model": "nowhere", "min_confidence": 0.2}},
    )
    source = yaml.safe_load(path.read_text())
    del source["tasks"]["module_gap"]
    source["tasks"]["tile_defects"]["classes"] = ["x", "y"]
    path.write_text(yaml.safe_dump(source))
    with pytest.raises(InputError) as refused:
        load_registry(path)
    where = {".".join(map(str, p.loc)): p.msg for p in refused.value.problems}
    assert where == {
        "models.bad.image_size_px": "must be a multiple of 32, at least 32",
        "models.bad.classes": "lists a class twice",
        "models.bad.card.epochs": "must be int",
        "models.bad.card.mAP50": "must be between 0 and 1",
        "models.bad.card.mAP50_95": "must be int or float",
        "models.weights.checkpoint": "must be an Ultralytics .pt or an .onnx file",
        "tasks.ppe.min_confidence": "must be between 0 and 1",
        "tasks.materials.model": "no model 'nowhere' in models",
        "tasks.tile_defects.classes": "not classes of untrained: y",
        "tasks.module_gap": "task missing from the registry",
    }
    with pytest.raises(InputError, match="no such file"):
        load_registry(tmp_path / "none.yaml")


def test_a_task_s_roi_model_is_one_of_the_registry_s_with_classes_of_the_task_s_model(tmp_path: Path) -> None:
    shipped = load_registry().task("installation")
    assert shipped.roi_model is not None and shipped.roi_model.image_size_px == 224
    assert set(shipped.roi_model.classes) == {"switch", "outlet", "board"} <= set(shipped.model.classes)
    assert load_registry().task("ppe").roi_model is None
    models = {"doors": model_entry("d.pt", ["door", "switch"]), "lights": model_entry("l.pt", ["switch", "lamp"])}
    tasks = {
        "installation": {"model": "doors", "min_confidence": 0.25, "roi_model": "lights"},
        "materials": {"model": "doors", "min_confidence": 0.25, "roi_model": "nowhere"},
    }
    with pytest.raises(InputError) as refused:
        load_registry(registry_file(tmp_path, models, tasks))
    assert {".".join(map(str, p.loc)): p.msg for p in refused.value.problems} == {
        "tasks.installation.roi_model": "classes not of doors: lamp",
        "tasks.materials.roi_model": "no model 'nowhere' in models",
    }


def test_each_unusable_checkpoint_is_refused_and_the_other_tasks_still_load(
    tmp_path: Path, own_checkpoint: Path
) -> None:
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a checkpoint" * 100)
    path = registry_file(
        tmp_path,
        {
            "missing": model_entry(tmp_path / "gone.pt", OWN_CLASSES),
            "corrupt": model_entry(corrupt, OWN_CLASSES),
            "mismatched": model_entry(own_checkpoint, ["door", "outlet"]),
            "ppe": model_entry(SHIPPED_WEIGHTS, PPE_CLASSES),
        },
        {
            "installation": {"model": "missing", "min_confidence": 0.25},
            "materials": {"model": "corrupt", "min_confidence": 0.25},
            "module_gap": {"model": "mismatched", "min_confidence": 0.25},
            "ppe": {"model": "ppe", "min_confidence": 0.3, "classes": ["helmet"]},
        },
    )
    registry = load_registry(path)
    with pytest.raises(InputError, match=r"Missing checkpoint: tasks\.installation\.model: .*gone\.pt: no such file"):
        load_task_detector("installation", registry)
    with pytest.raises(InputError, match=r"corrupt\.pt is not a readable YOLO model"):
        load_task_detector("materials", registry)
    with pytest.raises(
        InputError, match=r"own\.pt detects \['door', 'window'\], the registry lists \['door', 'outlet'\]"
    ):
        load_task_detector("module_gap", registry)
    ppe = load_task_detector("ppe", registry)  # reports only the task's classes, at its threshold
    assert ppe.class_ids == [0] and ppe.min_confidence == 0.3
    image = split(DATASET).val[0] if DATASET.is_dir() else None
    if image is not None:
        assert {b.class_name for b in ppe.detect(image.read_bytes())} <= {"helmet"}


def test_a_users_own_checkpoint_is_dropped_in_listed_and_exported(
    tmp_path: Path, own_checkpoint: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = registry_file(
        tmp_path,
        {"own": model_entry(own_checkpoint, OWN_CLASSES, size=64)},
        {"installation": {"model": "own", "min_confidence": 0.5}},
    )
    detector = load_task_detector("installation", load_registry(path))
    assert detector.names == {0: "door", 1: "window"}
    assert all(b.class_name in OWN_CLASSES for b in detector.detect(np.zeros((64, 64, 3), np.uint8)))

    assert main(["detect", "tasks", "--json", "--registry", str(path)]) == 0
    listed = {t["task"]: t for t in json.loads(capsys.readouterr().out)["tasks"]}
    assert listed["installation"]["weights_present"] and listed["installation"]["classes"] == OWN_CLASSES
    assert not listed["ppe"]["weights_present"] and listed["ppe"]["checkpoint"] is None


def test_a_dropped_in_checkpoint_exports_to_onnx_and_runs_from_the_registry(
    tmp_path: Path, own_checkpoint: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Exported into the detect worker's cache; the export runs from the registry with Ultralytics and with
    ONNX Runtime (the worker's backend) alike."""
    for module in ("onnx", "onnxslim", "onnxruntime"):  # the optional `export` dependencies
        pytest.importorskip(module)
    path = registry_file(
        tmp_path,
        {"own": model_entry(own_checkpoint, OWN_CLASSES, size=64)},
        {"installation": {"model": "own", "min_confidence": 0.5}},
    )
    monkeypatch.setattr("app.detection.onnx_detector.EXPORT_CACHE", tmp_path / "cache")
    detector = load_task_detector("installation", load_registry(path))
    assert main(["detect", "export", "--task", "installation", "--format", "onnx", "--registry", str(path)]) == 0
    [exported] = (tmp_path / "cache").glob("*.onnx")
    assert str(exported) in capsys.readouterr().out and not own_checkpoint.with_suffix(".onnx").exists()
    # The export runs from the registry like the .pt (Ultralytics keeps the class names in its metadata).
    onnx_registry = registry_file(
        tmp_path,
        {"own": model_entry(exported, OWN_CLASSES, size=64)},
        {"installation": {"model": "own", "min_confidence": 0.5}},
    )
    blank = np.zeros((64, 64, 3), np.uint8)
    for onnx in (False, True):
        onnx_detector = load_task_detector("installation", load_registry(onnx_registry), onnx=onnx)
        assert onnx_detector.names == detector.names
        assert onnx_detector.detect(blank) == detector.detect(blank)
    # The worker's backend on the .pt itself: the cached export, not a second one.
    assert load_task_detector("installation", load_registry(path), onnx=True).names == detector.names
    assert list((tmp_path / "cache").glob("*.onnx")) == [exported]


def test_the_tasks_command_says_which_tasks_have_weights(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["detect", "tasks"]) == 0
    lines = dict(line.split(": ", 1) for line in capsys.readouterr().out.splitlines())
    assert set(lines) == set(TASKS)
    assert "weights present, mAP50 0.531, mAP50-95 0.26" in lines["ppe"]
    assert "weights present, mAP50 0.59, mAP50-95 0.465" in lines["installation"]
    frame, roi = lines["installation"].split("; looks again with ")
    assert frame.endswith("door, window, switch, outlet, board")
    assert roi.startswith("installation-roi-yolov3-tinyu (yolov3-tinyu, weights present, mAP50 0.992")
    assert roi.endswith("switch, outlet, board")
    assert "no weights" in lines["materials"]


def test_training_a_task_without_data_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["detect", "train", "--task", "installation"]) == 2
    assert "the installation task needs --data" in capsys.readouterr().err


def test_train_runs_the_registry_s_architecture_and_plain_train_is_still_the_ppe_model(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import app.detection.train

    runs: list[tuple] = []
    monkeypatch.setattr(app.detection.train, "train", lambda *args, **kwargs: runs.append((*args, kwargs)) or tmp_path)
    data = str(tmp_path / "data.yaml")
    assert main(["detect", "train"]) == 0
    assert main(["detect", "train", "--task", "installation", "--data", data, "--hours", "0.1"]) == 0
    assert main(["detect", "train", "--task", "installation", "--data", data, "--arch", "yolov3u"]) == 0
    assert main(["detect", "train", "--from", "models/ppe-yolov8n.pt", "--image-size", "512", "--batch", "16"]) == 0
    fixed = ["--arch", "yolov8n", "--epochs", "3"]
    assert main(["detect", "train", "--task", "installation", "--data", data, *fixed]) == 0
    gentle = ["--from", "models/installation-yolov3-tinyu.pt", "--lr0", "0.0005", "--warmup-epochs", "0.25"]
    assert main(["detect", "train", "--task", "installation", "--data", data, *gentle]) == 0
    plain = {
        "architecture": "yolov8n", "name": "ppe", "image_size_px": 480, "batch": 32, "warmup_epochs": 3.0,
        "initial": None, "epochs": None, "lr0": None,
    }  # fmt: skip
    assert runs == [
        (DATASET, Path("var/train-ppe"), 0.9, plain),
        (
            Path(data),
            Path("var/train-installation"),
            0.1,
            {**plain, "architecture": "yolov3-tinyu", "name": "installation", "image_size_px": 416},
        ),
        (
            Path(data),
            Path("var/train-installation-yolov3u"),
            0.9,
            {**plain, "architecture": "yolov3u", "name": "installation", "image_size_px": 416},
        ),
        (  # fine-tuning the shipped weights at another size (models/train-ppe.sh)
            DATASET,
            Path("var/train-ppe"),
            0.9,
            {**plain, "image_size_px": 512, "batch": 16, "initial": Path("models/ppe-yolov8n.pt")},
        ),
        (  # a fixed number of epochs, as bench/architectures.py compares the architectures
            Path(data),
            Path("var/train-installation-yolov8n"),
            0.9,
            {**plain, "name": "installation", "image_size_px": 416, "epochs": 3},
        ),
        (  # a fine-tune at a lower learning rate, against forgetting (models/train-installation.sh's stage 4)
            Path(data),
            Path("var/train-installation"),
            0.9,
            {
                **plain,
                "architecture": "yolov3-tinyu",
                "name": "installation",
                "image_size_px": 416,
                "warmup_epochs": 0.25,
                "initial": Path("models/installation-yolov3-tinyu.pt"),
                "lr0": 0.0005,
            },
        ),
    ]


@needs_dataset
def test_eval_prints_the_task_s_map_on_a_val_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The PPE detector on 12 held-out images laid out as a YOLO data.yaml with a val folder."""
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    for image in split(DATASET).val[:12]:
        (tmp_path / "images" / image.name).symlink_to(image)
        (tmp_path / "labels" / f"{image.stem}.txt").symlink_to(image.parent.parent / "labels" / f"{image.stem}.txt")
    data = tmp_path / "data.yaml"
    data.write_text(
        yaml.safe_dump(
            {"path": str(tmp_path), "train": "images", "val": "images", "names": dict(enumerate(PPE_CLASSES))}
        )
    )
    assert main(["detect", "eval", "--task", "ppe", "--data", str(data), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) == {"task", "mAP50", "mAP50_95", "per_class", "images"}
    # One of the 12 label files mixes polygon and box rows: Ultralytics leaves that image out.
    assert result["task"] == "ppe" and result["images"] == 11
    assert 0.2 <= result["mAP50"] <= 1 and result["mAP50_95"] < result["mAP50"]  # bench: 0.53 on all 245
    assert set(result["per_class"]) <= set(PPE_CLASSES) and "helmet" in result["per_class"]
