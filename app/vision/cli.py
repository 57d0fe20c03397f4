"""Vision commands: ``insitu tags detect|render`` and ``insitu calibrate intrinsics|extrinsics|validate``.

Formats as ``../shared/CONVENTIONS.md`` states them (camera, bundle, points and extrinsics JSON; every
length in metres). ``tags detect --json`` prints one JSON object per image, one per line. Bad input: a
message on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.core.problems import InputError
from app.vision.bundles import TagBundle
from app.vision.calibration import calibrate_planar, calibrate_rig, find_correspondences
from app.vision.camera import Camera
from app.vision.extrinsics import (
    MarkerPlacement,
    calibrate_extrinsics_placements,
    parse_extrinsics,
    parse_point_pairs,
    validation_residual_mm,
)
from app.vision.pipeline import FramePoseEstimator
from app.vision.tag_images import tag_image
from app.vision.tags import BACKENDS, TagDetector


def _read_json(path: str) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise InputError.at(f"{path} is not JSON", f"{exc.msg} (line {exc.lineno}, column {exc.colno})") from exc


def _read_gray(path: str) -> np.ndarray:
    if not Path(path).is_file():
        raise InputError.at("Cannot read image", f"{path}: no such file")
    gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise InputError.at("Cannot read image", f"{path}: not an image OpenCV can read")
    return gray


def _emit(args: argparse.Namespace, value: dict[str, Any], text: str) -> None:
    from app.cli import emit_json

    if args.json:
        emit_json(value)
    else:
        print(text)


def _detect(args: argparse.Namespace) -> int:
    camera = Camera.from_json(_read_json(args.camera))
    bundles = [TagBundle.from_json(_read_json(path)) for path in args.bundle]
    estimator = FramePoseEstimator(camera, args.tag_size, bundles, backend=args.backend, decimate=args.decimate)
    for path in args.images:
        frame = estimator.process(_read_gray(path))
        summary = ", ".join(f"{t.id}@{np.linalg.norm(t.T_camera_tag[:3, 3]):.3f}m" for t in frame.tags)
        _emit(args, {"image": path, **frame.to_json()}, f"{path}: {summary or 'no tags'}")
    return 0


def _render(args: argparse.Namespace) -> int:
    image = tag_image(args.id, args.size_px)
    if not cv2.imwrite(args.output, image):
        raise InputError.at("Cannot write image", f"{args.output}: unknown image type or unwritable")
    return 0


def _intrinsics(args: argparse.Namespace) -> int:
    rig = TagBundle.from_json(_read_json(args.rig))
    detector = TagDetector(args.backend)
    images = [_read_gray(path) for path in args.images]
    sizes = {image.shape for image in images}
    if len(sizes) > 1:
        raise InputError.at("Cannot calibrate", "the images are not all the same size", "images")
    height, width = images[0].shape
    views = [find_correspondences(image, rig, detector, path) for image, path in zip(images, args.images, strict=True)]
    calibrate = calibrate_planar if args.method == "planar" else calibrate_rig
    result = calibrate(views, width, height)
    report = result.to_json()
    summary = (
        f"fx {result.camera.fx:.2f} fy {result.camera.fy:.2f} cx {result.camera.cx:.2f} cy {result.camera.cy:.2f}"
        f" dist {np.round(result.camera.dist, 5).tolist()} rms {result.rms_px:.3f} px"
        f" ({len(result.images_used)} images)"
    )
    _emit(args, report, summary)
    return 0


def _extrinsics(args: argparse.Namespace) -> int:
    camera = Camera.from_json(_read_json(args.camera))
    marker = TagBundle.from_json(_read_json(args.marker))
    views = [(args.image, args.points), *args.placement]
    placements = [MarkerPlacement(_read_gray(image), *parse_point_pairs(_read_json(points))) for image, points in views]
    result = calibrate_extrinsics_placements(placements, camera, marker, TagDetector(args.backend))
    summary = (
        f"T_base_camera t = {np.round(result.T_base_camera[:3, 3], 4).tolist()} m from {result.placements}"
        f" placement(s); reprojection {result.reprojection_rms_px:.3f} px;"
        f" registration {result.registration_rms_mm:.3f} mm"
    )
    _emit(args, result.to_json(), summary)
    return 0


def _validate(args: argparse.Namespace) -> int:
    camera = Camera.from_json(_read_json(args.camera))
    T_base_camera = parse_extrinsics(_read_json(args.extrinsics))
    marker = TagBundle.from_json(_read_json(args.marker))
    X_base, X_marker = parse_point_pairs(_read_json(args.points))
    residual = validation_residual_mm(
        _read_gray(args.image), camera, T_base_camera, marker, X_base, X_marker, TagDetector(args.backend)
    )
    _emit(args, {"residual_mm": residual}, f"validation residual {residual:.3f} mm")
    return 0


def _backend_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--backend", choices=BACKENDS, default="apriltag", help="tag detector (default apriltag)")


def register(sub: argparse._SubParsersAction) -> None:
    tags = sub.add_parser("tags", help="detect tag36h11 tags and their poses; render official tag images")
    tags_sub = tags.add_subparsers(dest="tags_command", required=True, metavar="COMMAND")

    detect = tags_sub.add_parser("detect", help="tag and bundle poses in images")
    detect.add_argument("images", nargs="+", metavar="IMAGE")
    detect.add_argument("--camera", required=True, metavar="CAMERA.json")
    detect.add_argument("--tag-size", required=True, type=float, metavar="M", help="black-square edge, metres")
    detect.add_argument("--bundle", action="append", default=[], metavar="BUNDLE.json", help="repeatable")
    detect.add_argument("--decimate", type=float, default=2.0)
    _backend_option(detect)
    detect.add_argument("--json", action="store_true")
    detect.set_defaults(handler=_detect)

    render = tags_sub.add_parser("render", help="write the official tag36h11 image of one id")
    render.add_argument("id", type=int)
    render.add_argument("--size-px", type=int, required=True, help="image edge including the white border")
    render.add_argument("-o", "--output", required=True, metavar="TAG.png")
    render.set_defaults(handler=_render)

    calibrate = sub.add_parser("calibrate", help="camera intrinsics, extrinsics, validation (first paper 3.2)")
    cal_sub = calibrate.add_subparsers(dest="calibrate_command", required=True, metavar="COMMAND")

    intrinsics = cal_sub.add_parser("intrinsics", help="K and distortion from images of a 3D tag rig")
    intrinsics.add_argument("images", nargs="+", metavar="IMAGE")
    intrinsics.add_argument("--rig", required=True, metavar="RIG.json")
    intrinsics.add_argument(
        "--method",
        choices=("rig", "planar"),
        default="rig",
        help="rig: DLT + bundle adjustment (the paper's); planar: OpenCV on a flat tag board, to compare",
    )
    _backend_option(intrinsics)
    intrinsics.add_argument("--json", action="store_true")
    intrinsics.set_defaults(handler=_intrinsics)

    extrinsics = _marker_command(cal_sub, "extrinsics", "T_base_camera from pinpointed marker points and an image")
    extrinsics.add_argument(
        "--placement",
        nargs=2,
        action="append",
        default=[],
        metavar=("IMAGE", "POINTS.json"),
        help="another placement of the marker, adjusted together with the first (repeatable)",
    )
    extrinsics.set_defaults(handler=_extrinsics)
    validate = _marker_command(cal_sub, "validate", "the paper's eq. 2 residual at a new marker pose")
    validate.add_argument("--extrinsics", required=True, metavar="EXTRINSICS.json")
    validate.set_defaults(handler=_validate)


def _marker_command(cal_sub: argparse._SubParsersAction, name: str, help_text: str) -> argparse.ArgumentParser:
    """A calibration command on one image of the marker and the points pinpointed on it."""
    parser = cal_sub.add_parser(name, help=help_text)
    parser.add_argument("image", metavar="IMAGE")
    parser.add_argument("--camera", required=True, metavar="CAMERA.json")
    parser.add_argument("--marker", required=True, metavar="BUNDLE.json")
    parser.add_argument("--points", required=True, metavar="POINTS.json")
    _backend_option(parser)
    parser.add_argument("--json", action="store_true")
    return parser
