"""The task registry (``models/registry.yaml``): the second paper's six inspection tasks and their detectors.

Each task (installation, materials, module_gap, wall_defects, tile_defects, ppe) names the model it runs;
several tasks may share one model and report different classes of it. A model has a checkpoint (an
Ultralytics ``.pt`` or its ONNX export, or none yet), its classes in id order, its architecture and image
size, and a model card (data, split seed, epochs, training time and machine, mAP on the validation split).

Reading the registry checks its fields and never opens a checkpoint, so one broken task leaves the others
usable; :func:`load_task_detector` opens one task's checkpoint (with Ultralytics, or its ONNX export with ONNX
Runtime) and refuses, each with its own message, a task
without trained weights, a checkpoint that is missing, one that is not a readable model, and one whose
classes differ from the registry's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from app.core.problems import InputError, InputProblem
from app.detection.detector import Detector
from app.detection.onnx_detector import OnnxDetector

REGISTRY_PATH = Path(__file__).resolve().parents[2] / "models" / "registry.yaml"
TASKS = ("installation", "materials", "module_gap", "wall_defects", "tile_defects", "ppe")
"""The second paper's inspection tasks; a registry lists every one of them."""
CARD_FIELDS = ("data", "split_seed", "epochs", "training_hours", "machine", "mAP50", "mAP50_95")
CHECKPOINT_SUFFIXES = (".pt", ".onnx")


@dataclass(frozen=True)
class ModelCard:
    """How a model's weights were made and what they reached on their validation split."""

    data: str
    split_seed: int
    epochs: int
    training_hours: float
    machine: str
    mAP50: float
    mAP50_95: float

    def to_json(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in CARD_FIELDS}


@dataclass(frozen=True)
class TaskModel:
    """A detector of the registry: ``checkpoint`` (absolute; None without trained weights), its ``classes`` in
    id order, ``architecture`` (an Ultralytics model file's name without ``.yaml``) and ``image_size_px``."""

    name: str
    checkpoint: Path | None
    architecture: str
    image_size_px: int
    classes: tuple[str, ...]
    card: ModelCard | None


@dataclass(frozen=True)
class Task:
    """An inspection task: the model it runs, the model classes it reports and its confidence threshold;
    ``roi_model``: the model that looks again at the regions where the BIM expects an item of its classes
    (``app.detection.roi``), None when the task has none."""

    name: str
    model: TaskModel
    classes: tuple[str, ...]
    min_confidence: float
    roi_model: TaskModel | None = None

    @property
    def has_weights(self) -> bool:
        return self.model.checkpoint is not None

    def to_json(self) -> dict[str, Any]:
        roi = self.roi_model
        return {
            "task": self.name,
            **_model_json(self.model),
            "classes": list(self.classes),
            "min_confidence": self.min_confidence,
            "roi_model": None if roi is None else {**_model_json(roi), "classes": list(roi.classes)},
        }


def _model_json(model: TaskModel) -> dict[str, Any]:
    return {
        "model": model.name,
        "architecture": model.architecture,
        "image_size_px": model.image_size_px,
        "checkpoint": str(model.checkpoint) if model.checkpoint else None,
        "weights_present": bool(model.checkpoint and model.checkpoint.is_file()),
        "card": model.card.to_json() if model.card else None,
    }


@dataclass(frozen=True)
class Registry:
    path: Path
    tasks: dict[str, Task]

    def task(self, name: str) -> Task:
        if name not in self.tasks:
            raise InputError.at("Unknown task", f"not one of {', '.join(self.tasks)}", "task")
        return self.tasks[name]


def _field(source: dict[str, Any], name: str, kinds: tuple[type, ...], loc: tuple, problems: list[InputProblem]) -> Any:
    """``source[name]`` when it is one of ``kinds`` (a bool is no number); else a problem at its field."""
    value = source.get(name)
    if isinstance(value, kinds) and not isinstance(value, bool):
        return value
    wanted = " or ".join("null" if k is type(None) else k.__name__ for k in kinds)
    problems.append(InputProblem(f"must be {wanted}", (*loc, name)))
    return None


def _class_names(value: Any, loc: tuple, problems: list[InputProblem]) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(c, str) and c for c in value):
        problems.append(InputProblem("must be a non-empty list of class names", loc))
        return ()
    if len(set(value)) != len(value):
        problems.append(InputProblem("lists a class twice", loc))
    return tuple(value)


def _card(value: Any, loc: tuple, problems: list[InputProblem]) -> ModelCard | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        problems.append(InputProblem("must be a mapping or null", loc))
        return None
    kinds = {"data": (str,), "split_seed": (int,), "epochs": (int,), "training_hours": (int, float), "machine": (str,)}
    fields = {name: _field(value, name, kind, loc, problems) for name, kind in kinds.items()}
    for metric in ("mAP50", "mAP50_95"):
        fields[metric] = _field(value, metric, (int, float), loc, problems)
        if fields[metric] is not None and not 0 <= fields[metric] <= 1:
            problems.append(InputProblem("must be between 0 and 1", (*loc, metric)))
    return None if any(v is None for v in fields.values()) else ModelCard(**fields)


def _model(name: str, source: Any, folder: Path, problems: list[InputProblem]) -> TaskModel | None:
    loc = ("models", name)
    if not isinstance(source, dict):
        problems.append(InputProblem("must be a mapping", loc))
        return None
    checkpoint = _field(source, "checkpoint", (str, type(None)), loc, problems)
    if checkpoint is not None and Path(checkpoint).suffix not in CHECKPOINT_SUFFIXES:
        problems.append(InputProblem("must be an Ultralytics .pt or an .onnx file", (*loc, "checkpoint")))
    architecture = _field(source, "architecture", (str,), loc, problems)
    size = _field(source, "image_size_px", (int,), loc, problems)
    if size is not None and (size < 32 or size % 32):
        problems.append(InputProblem("must be a multiple of 32, at least 32", (*loc, "image_size_px")))
    classes = _class_names(source.get("classes"), (*loc, "classes"), problems)
    card = _card(source.get("card"), (*loc, "card"), problems)
    if checkpoint is None and card is not None:
        problems.append(InputProblem("a model without a checkpoint has no card", (*loc, "card")))
    path = None if checkpoint is None else (folder / checkpoint).resolve()
    return TaskModel(name, path, architecture or "", size or 0, classes, card)


def _task(name: str, source: Any, models: dict[str, TaskModel | None], problems: list[InputProblem]) -> Task | None:
    loc = ("tasks", name)
    if not isinstance(source, dict):
        problems.append(InputProblem("must be a mapping", loc))
        return None
    model_name = _field(source, "model", (str,), loc, problems)
    if model_name is not None and model_name not in models:
        problems.append(InputProblem(f"no model {model_name!r} in models", (*loc, "model")))
    model = models.get(model_name or "")
    threshold = _field(source, "min_confidence", (int, float), loc, problems)
    if threshold is not None and not 0 < threshold < 1:
        problems.append(InputProblem("must be between 0 and 1", (*loc, "min_confidence")))
    roi_name = _field(source, "roi_model", (str, type(None)), loc, problems)
    roi_model = models.get(roi_name or "")
    if roi_name is not None and roi_name not in models:
        problems.append(InputProblem(f"no model {roi_name!r} in models", (*loc, "roi_model")))
    elif roi_model is not None and model is not None and set(roi_model.classes) - set(model.classes):
        wrong = ", ".join(sorted(set(roi_model.classes) - set(model.classes)))
        problems.append(InputProblem(f"classes not of {model.name}: {wrong}", (*loc, "roi_model")))
    if model is None:
        return None
    classes = model.classes
    if "classes" in source:
        classes = _class_names(source["classes"], (*loc, "classes"), problems)
        unknown = sorted(set(classes) - set(model.classes))
        if unknown:
            problems.append(InputProblem(f"not classes of {model.name}: {', '.join(unknown)}", (*loc, "classes")))
    return Task(name, model, classes, float(threshold or 0.0), roi_model)


def parse_registry(source: Any, folder: Path, path: Path) -> Registry:
    """The registry from its parsed YAML ``source``; checkpoints relative to ``folder``. Every problem found
    is raised at once, each at its task's or model's field."""
    if not isinstance(source, dict):
        raise InputError.at("Invalid task registry", "must be a mapping with models and tasks", str(path))
    problems: list[InputProblem] = []
    models_source, tasks_source = source.get("models"), source.get("tasks")
    for key, value in (("models", models_source), ("tasks", tasks_source)):
        if not isinstance(value, dict) or not value:
            problems.append(InputProblem("must be a non-empty mapping", (key,)))
    if problems:
        raise InputError("Invalid task registry", problems)
    models = {name: _model(str(name), m, folder, problems) for name, m in models_source.items()}
    tasks = {name: _task(str(name), t, models, problems) for name, t in tasks_source.items()}
    problems += [InputProblem("task missing from the registry", ("tasks", name)) for name in TASKS if name not in tasks]
    if problems:
        raise InputError("Invalid task registry", problems)
    return Registry(path, {name: task for name, task in tasks.items() if task is not None})


def load_registry(path: Path = REGISTRY_PATH) -> Registry:
    """The registry file at ``path`` (by default the shipped ``models/registry.yaml``), checked."""
    try:
        source = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise InputError.at("Invalid task registry", f"no such file: {path}", "registry") from None
    except yaml.YAMLError as exc:
        raise InputError.at("Invalid task registry", f"not YAML: {exc}", str(path)) from None
    return parse_registry(source, path.parent, path)


def load_task_detector(
    task: str | Task, registry: Registry | None = None, *, onnx: bool = False
) -> Detector | OnnxDetector:
    """The detector of ``task`` (a name in ``registry``, by default the shipped one), reporting the task's
    classes at its threshold: Ultralytics on the checkpoint, or with ``onnx`` ONNX Runtime on its export (the
    detect worker's; a ``.pt`` is exported once, cached). Refused: a task without trained weights, a missing
    checkpoint, one that cannot be read, one whose class names differ from the registry's."""
    if isinstance(task, str):
        task = (registry or load_registry()).task(task)
    model, loc = task.model, ("tasks", task.name, "model")
    if model.checkpoint is None:
        raise InputError.at(
            "Task not trained",
            f"the {task.name} task's model {model.name} has no trained weights yet "
            f"(insitu detect train --task {task.name}, then set its checkpoint in the registry)",
            *loc,
        )
    if not model.checkpoint.is_file():
        raise InputError.at("Missing checkpoint", f"{model.checkpoint}: no such file ({model.name})", *loc)
    backend = OnnxDetector if onnx else Detector
    detector = backend(model.checkpoint, task.min_confidence, model.image_size_px, classes=task.classes)
    found = tuple(detector.names[i] for i in sorted(detector.names))
    if found != model.classes:
        raise InputError.at(
            "Checkpoint classes differ",
            f"{model.checkpoint.name} detects {list(found)}, the registry lists {list(model.classes)} ({model.name})",
            *loc,
        )
    return detector
