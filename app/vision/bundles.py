"""Tag bundles: rigid sets of tags with a known layout (a building marker, a block marker, a calibration rig).

JSON (``../shared/CONVENTIONS.md``): ``{"name", "family": "tag36h11", "tags": [{"id", "size_m",
"T_bundle_tag": 4x4}]}``, lengths in metres. The layouts of the first paper (section 3.2 and 4.1) are built
by the functions below and ship as JSON under ``app/vision/bundles/``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from app.core.problems import InputError, InputProblem
from app.geometry.transforms import apply, is_rigid, make_T
from app.vision.camera import json_object
from app.vision.tag_images import FAMILY, check_tag_id
from app.vision.tags import tag_corners

BUNDLE_DIR = Path(__file__).parent / "bundles"


@dataclass(frozen=True)
class BundleTag:
    """One tag of a bundle: its id, black-square edge ``size_m`` and pose ``T_bundle_tag``."""

    id: int
    size_m: float
    T_bundle_tag: np.ndarray

    def corners_bundle(self) -> np.ndarray:
        """The tag's corners (4 x 3, metres) in the bundle frame, in detection order."""
        return apply(self.T_bundle_tag, tag_corners(self.size_m))


@dataclass(frozen=True)
class TagBundle:
    """A rigid set of tags whose poses in the bundle frame are known."""

    name: str
    tags: tuple[BundleTag, ...]
    family: str = FAMILY

    @cached_property
    def by_id(self) -> dict[int, BundleTag]:
        return {t.id: t for t in self.tags}

    @cached_property
    def is_planar(self) -> bool:
        """True when every corner lies in one plane (to 0.1 mm)."""
        corners = np.vstack([t.corners_bundle() for t in self.tags])
        centred = corners - corners.mean(axis=0)
        return bool(np.linalg.svd(centred, compute_uv=False)[-1] / np.sqrt(len(corners)) < 1e-4)

    @classmethod
    def from_json(cls, source: str | bytes | dict[str, Any]) -> TagBundle:
        """Parse the bundle JSON (text or decoded); bad fields raise ``InputError`` with their path."""
        source = json_object(source, "Invalid tag bundle", "name, family, tags")
        problems: list[InputProblem] = []
        name = source.get("name")
        if not isinstance(name, str) or not name:
            problems.append(InputProblem("must be a non-empty string", ("name",)))
        if source.get("family", FAMILY) != FAMILY:
            problems.append(InputProblem(f"only {FAMILY} is supported", ("family",)))
        raw_tags = source.get("tags")
        if not isinstance(raw_tags, list) or not raw_tags:
            problems.append(InputProblem("must be a non-empty list", ("tags",)))
            raw_tags = []
        tags = []
        for i, raw in enumerate(raw_tags):
            tag = _parse_tag(raw, i, problems)
            if tag is not None:
                if any(t.id == tag.id for t in tags):
                    problems.append(InputProblem(f"tag id {tag.id} appears twice", ("tags", i, "id")))
                tags.append(tag)
        if problems:
            raise InputError("Invalid tag bundle", problems)
        return cls(name, tuple(tags))

    @classmethod
    def load(cls, path: str | Path) -> TagBundle:
        """Read a bundle JSON file."""
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise InputError.at("Invalid tag bundle", f"cannot read {path}: {exc.strerror}") from exc
        return cls.from_json(text)

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "family": self.family,
            "tags": [
                {"id": t.id, "size_m": t.size_m, "T_bundle_tag": np.round(t.T_bundle_tag, 12).tolist()}
                for t in self.tags
            ],
        }


def _parse_tag(raw: Any, i: int, problems: list[InputProblem]) -> BundleTag | None:
    if not isinstance(raw, dict):
        problems.append(InputProblem("must be an object with id, size_m, T_bundle_tag", ("tags", i)))
        return None
    ok = True
    try:
        tag_id = check_tag_id(raw.get("id"), "tags", i, "id")
    except InputError as exc:
        problems.extend(exc.problems)
        ok = False
    size = raw.get("size_m")
    if isinstance(size, bool) or not isinstance(size, int | float) or not 0 < size < 100:
        problems.append(InputProblem("must be a positive length in metres", ("tags", i, "size_m")))
        ok = False
    try:
        T = np.asarray(raw.get("T_bundle_tag"), dtype=float)
    except (TypeError, ValueError):
        T = np.zeros(0)
    if not is_rigid(T, tol=1e-5):
        problems.append(InputProblem("must be a 4x4 rigid transform", ("tags", i, "T_bundle_tag")))
        ok = False
    return BundleTag(tag_id, float(size), T) if ok else None


def tag_grid(name: str, rows: int, cols: int, size_m: float, pitch_m: float, first_id: int = 0) -> TagBundle:
    """A planar board of ``rows`` x ``cols`` tags, ids row by row; the bundle frame is the board's centre,
    axes as the tags' (x right, y down, z into the board)."""
    tags = []
    for r in range(rows):
        for c in range(cols):
            xy = ((c - (cols - 1) / 2) * pitch_m, (r - (rows - 1) / 2) * pitch_m)
            tags.append(BundleTag(first_id + r * cols + c, size_m, make_T(t=(xy[0], xy[1], 0.0))))
    return TagBundle(name, tuple(tags))


def building_marker(name: str = "building-marker", first_id: int = 0) -> TagBundle:
    """The first paper's building reference (and extrinsic calibration) marker: 4 tags of 276 mm, 2 x 2,
    centres 380 mm apart; frame at the board's centre."""
    return tag_grid(name, 2, 2, 0.276, 0.380, first_id)


# A block of the first paper: 170 x 70 x 20 mm MDF with two different 56 mm tags.
BLOCK_SIZE_M = (0.170, 0.070, 0.020)
BLOCK_TAG_SIZE_M = 0.056


def block_marker(name: str, tag_ids: tuple[int, int]) -> TagBundle:
    """A block's marker: its two 56 mm tags side by side on the 170 x 70 mm top face, 85 mm apart. The
    bundle frame is the block's centre, x along its length, y across, z down (into the top face)."""
    top_z = -BLOCK_SIZE_M[2] / 2
    tags = tuple(
        BundleTag(tag_id, BLOCK_TAG_SIZE_M, make_T(t=(x, 0.0, top_z)))
        for tag_id, x in zip(tag_ids, (-0.0425, 0.0425), strict=True)
    )
    return TagBundle(name, tags)


def calibration_rig(name: str = "calibration-rig", first_id: int = 200, size_m: float = 0.075) -> TagBundle:
    """The first paper's 3D calibration rig: 18 tags on two planes meeting at 90 degrees, 3 x 3 on each.

    The rig opens towards the camera like a book: the fold is the bundle's y axis (down), the bundle's
    z axis points away from the camera, bisecting the planes; the left plane runs from the fold towards
    -x and -z, the right plane towards +x and -z. Tag centres lie 0.07, 0.17 and 0.27 m from the fold
    and -0.1, 0, 0.1 m along it.
    """
    s = 1.0 / np.sqrt(2.0)
    tags = []
    for side, along in ((0, np.array([-s, 0.0, -s])), (1, np.array([s, 0.0, -s]))):
        x_tag = along if side else -along  # tag x points right as seen by the camera
        y_tag = np.array([0.0, 1.0, 0.0])
        R = np.column_stack((x_tag, y_tag, np.cross(x_tag, y_tag)))
        for row, y in enumerate((-0.1, 0.0, 0.1)):
            for k, d in enumerate((0.07, 0.17, 0.27)):
                tag_id = first_id + side * 9 + row * 3 + k
                tags.append(BundleTag(tag_id, size_m, make_T(R, along * d + np.array([0.0, y, 0.0]))))
    return TagBundle(name, tuple(tags))
