"""Benchmark: tag detection and pose accuracy and speed on rendered 1280x960 frames with known poses.

Each frame shows four tag36h11 tags (56, 100 or 276 mm, 20 to 220 px across, tilted up to 60 degrees,
any in-plane angle) in front of a lit wall, through a camera with barrel distortion, with random
exposure, vignetting, per-tag lighting gain and gradient, defocus and motion blur, and sensor noise.
Compared, one thread each, AprilTag decimate 2:

- ``insitu/apriltag`` and ``insitu/aruco``: ``app.vision.pipeline.FramePoseEstimator`` with either
  backend (corner undistortion, IPPE, LM); ``insitu/apriltag, undistorted image`` undistorts the whole
  frame before detection instead (``undistort_image=True``);
- ``raw apriltag-python``: the AprilTag 3 binding's ``detect`` + ``estimate_tag_pose`` (no distortion),
  and its ``detect`` alone (what the pose step adds is the difference);
- ``raw pupil-apriltags``: ``Detector.detect(estimate_tag_pose=True)`` (no distortion);
- ``raw opencv aruco``: ``ArucoDetector`` (default parameters) + ``solvePnP(SOLVEPNP_IPPE_SQUARE)`` with
  the distortion.

Recall counts tags found with the right id; errors are over the tags a method found: translation error
relative to the tag's range, rotation error in degrees; time is detection plus poses, per frame.

    python -m bench.tags --frames 60

``--second-look`` instead compares tag recall and detection time of AprilTag 3 at decimate 1, at decimate 2,
at decimate 2 followed by ``TagDetector(second_look=True)``'s look at decimate 1 around small dark blobs
(``app.vision.small_tags``), and as the pose worker searches, at decimate 4 with each found tag pinpointed at
decimate 1 and the second look, all four interleaved frame by frame.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import dataclass

import apriltag
import cv2
import numpy as np
import pupil_apriltags

from app.geometry.transforms import make_T, rotation_angle_rad
from app.vision.camera import Camera
from app.vision.pipeline import FramePoseEstimator
from app.vision.tags import ARUCO_TO_APRILTAG_CORNERS, TagDetector, tag_corners
from sim.fiducials import plain_quad, tag_quad
from sim.render import Imaging, Renderer, Scene
from workers.pose import STREAM_DECIMATE

CAMERA = Camera.from_intrinsics(1050.0, 1040.0, 652.0, 471.0, 1280, 960, dist=(-0.21, 0.06, 0.0008, -0.0006, 0.0))
SIZES_M = (0.056, 0.1, 0.276)
TAGS_PER_FRAME = 4
MAX_TILT_DEG = 60.0


def size_of(tag_id: int) -> float:
    """Every id has one size in this benchmark, as on a site."""
    return SIZES_M[tag_id % len(SIZES_M)]


@dataclass(frozen=True)
class Frame:
    gray: np.ndarray
    truth: dict[int, np.ndarray]  # id -> T_camera_tag


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A tag facing the camera, tilted up to MAX_TILT_DEG about a random in-plane axis, any in-plane angle."""
    spin = rng.uniform(0, 2 * np.pi)
    axis_angle = rng.uniform(0, 2 * np.pi)
    tilt = np.radians(rng.uniform(0, MAX_TILT_DEG))
    axis = np.array([np.cos(axis_angle), np.sin(axis_angle), 0.0]) * tilt
    return cv2.Rodrigues(axis)[0] @ cv2.Rodrigues(np.array([0.0, 0.0, spin]))[0]


def make_frame(renderer: Renderer, rng: np.random.Generator, seed: int) -> Frame:
    """One frame: a tag in each quarter of the image, none overlapping another."""
    ids = rng.choice(587, TAGS_PER_FRAME, replace=False)
    truth: dict[int, np.ndarray] = {}
    quads = []
    cell_w, cell_h = CAMERA.width / 2, CAMERA.height / 2
    for cell, tag_id in enumerate(ids):
        x0, y0 = (cell % 2) * cell_w, (cell // 2) * cell_h
        size = size_of(int(tag_id))
        for _ in range(50):
            z = float(np.clip(CAMERA.fx * size / rng.uniform(20, 220), 0.4, 8.0))
            u = x0 + cell_w * rng.uniform(0.3, 0.7)
            v = y0 + cell_h * rng.uniform(0.3, 0.7)
            T = make_T(
                _random_rotation(rng), z * np.array([(u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy, 1])
            )
            printed = CAMERA.project((T[:3, :3] @ (tag_corners(size) * 1.25).T).T + T[:3, 3])
            if (
                np.all(printed[:, 0] > x0 + 4)
                and np.all(printed[:, 0] < x0 + cell_w - 4)
                and np.all(printed[:, 1] > y0 + 4)
                and np.all(printed[:, 1] < y0 + cell_h - 4)
            ):
                break
        else:
            continue
        truth[int(tag_id)] = T
        quad = tag_quad(int(tag_id), size, T, gain=rng.uniform(0.6, 1.2))
        quad.gradient = (rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4))
        quads.append(quad)
    wall = plain_quad(np.array([[-9, -7, 9.0], [9, -7, 9.0], [9, 7, 9.0], [-9, 7, 9.0]]), int(rng.integers(60, 180)))
    wall.gradient = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
    imaging = Imaging.varied(rng)
    return Frame(renderer.render(Scene([wall, *quads], 100), np.eye(4), imaging, seed=seed), truth)


Method = Callable[[np.ndarray], dict[int, np.ndarray]]


def insitu_method(backend: str, undistort_image: bool = False) -> Method:
    sizes = {i: size_of(i) for i in range(587)}
    estimator = FramePoseEstimator(CAMERA, 0.1, backend=backend, tag_sizes_m=sizes, undistort_image=undistort_image)
    return lambda gray: {t.id: t.T_camera_tag for t in estimator.process(gray).tags}


def raw_apriltag() -> Method:
    detector = apriltag.apriltag("tag36h11", threads=1, decimate=2.0)
    fx, fy, cx, cy = CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy

    def run(gray: np.ndarray) -> dict[int, np.ndarray]:
        out = {}
        for d in detector.detect(gray):
            pose = detector.estimate_tag_pose(d, size_of(int(d["id"])), fx, fy, cx, cy)
            out[int(d["id"])] = make_T(pose["R"], np.ravel(pose["t"]))
        return out

    return run


def raw_apriltag_detection_only() -> Method:
    """Detection alone (no poses): the reference for what the pose step adds."""
    detector = apriltag.apriltag("tag36h11", threads=1, decimate=2.0)

    def run(gray: np.ndarray) -> dict[int, np.ndarray]:
        detector.detect(gray)
        return {}

    return run


def raw_pupil() -> Method:
    detector = pupil_apriltags.Detector(families="tag36h11", nthreads=1, quad_decimate=2.0)
    params = (CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy)

    def run(gray: np.ndarray) -> dict[int, np.ndarray]:
        found = detector.detect(gray, estimate_tag_pose=True, camera_params=params, tag_size=1.0)
        # The pose scales with the tag size: unit tags, then each one's own size.
        return {int(d.tag_id): make_T(d.pose_R, np.ravel(d.pose_t) * size_of(int(d.tag_id))) for d in found}

    return run


def raw_aruco() -> Method:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    detector = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())

    def run(gray: np.ndarray) -> dict[int, np.ndarray]:
        corners, ids, _ = detector.detectMarkers(gray)
        out = {}
        for tag_id, c in zip(np.ravel(ids) if ids is not None else [], corners, strict=True):
            image_points = c.reshape(4, 2)[ARUCO_TO_APRILTAG_CORNERS].astype(np.float64)
            _, rvec, tvec = cv2.solvePnP(
                tag_corners(size_of(int(tag_id))), image_points, CAMERA.K, CAMERA.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE
            )
            out[int(tag_id)] = make_T(cv2.Rodrigues(rvec)[0], tvec.ravel())
        return out

    return run


METHODS: dict[str, Callable[[], Method]] = {
    "insitu/apriltag": lambda: insitu_method("apriltag"),
    "insitu/apriltag, undistorted image": lambda: insitu_method("apriltag", undistort_image=True),
    "insitu/aruco": lambda: insitu_method("aruco"),
    "raw apriltag-python": raw_apriltag,
    "raw apriltag-python, detection only": raw_apriltag_detection_only,
    "raw pupil-apriltags": raw_pupil,
    "raw opencv aruco": raw_aruco,
}


def evaluate(frames: list[Frame], repeat: int = 1) -> dict[str, dict[str, float]]:
    """Every method on every frame: recall, false detections, pose errors, time per frame (best of
    ``repeat`` runs of each frame, methods interleaved frame by frame so that load hits them alike)."""
    methods = {name: make() for name, make in METHODS.items()}
    stats = {name: {"found": 0, "false": 0, "rel": [], "rot": [], "ms": []} for name in methods}
    present = sum(len(f.truth) for f in frames)
    for frame in frames:
        for name, method in methods.items():
            best = np.inf
            for _ in range(repeat):
                start = time.perf_counter()
                poses = method(frame.gray)
                best = min(best, (time.perf_counter() - start) * 1e3)
            s = stats[name]
            s["ms"].append(best)
            for tag_id, T in poses.items():
                truth = frame.truth.get(tag_id)
                if truth is None:
                    s["false"] += 1
                    continue
                s["found"] += 1
                s["rel"].append(np.linalg.norm(T[:3, 3] - truth[:3, 3]) / np.linalg.norm(truth[:3, 3]))
                s["rot"].append(np.degrees(rotation_angle_rad(T[:3, :3], truth[:3, :3])))
    return {
        name: {
            "recall": s["found"] / present,
            "false_detections": s["false"],
            "translation_rel_median": float(np.median(s["rel"])) if s["rel"] else None,
            "translation_rel_p95": float(np.percentile(s["rel"], 95)) if s["rel"] else None,
            "rotation_deg_median": float(np.median(s["rot"])) if s["rot"] else None,
            "ms_per_frame": float(np.median(s["ms"])),
        }
        for name, s in stats.items()
    }


SECOND_LOOK_DETECTORS: dict[str, Callable[[], TagDetector]] = {
    "AprilTag 3, decimate 2": lambda: TagDetector(decimate=2.0),
    "AprilTag 3, decimate 1": lambda: TagDetector(decimate=1.0),
    "decimate 2 + second look": lambda: TagDetector(decimate=2.0, second_look=True),
    "the pose worker's: decimate 4, pinpointed, + second look": lambda: TagDetector(
        decimate=STREAM_DECIMATE, second_look=True, pinpoint=True
    ),
}


def second_look_recall(frames: list[Frame], repeat: int = 1) -> dict[str, dict[str, float]]:
    """Recall, false detections and detection time (best of ``repeat`` per frame, detectors interleaved
    frame by frame) of each of ``SECOND_LOOK_DETECTORS``; time also as the median over frames of the ratio
    to decimate 2 on the same frame."""
    detectors = {name: make() for name, make in SECOND_LOOK_DETECTORS.items()}
    found = dict.fromkeys(detectors, 0)
    false = dict.fromkeys(detectors, 0)
    ms: dict[str, list[float]] = {name: [] for name in detectors}
    for frame in frames:
        for name, detector in detectors.items():
            best = np.inf
            for _ in range(repeat):
                start = time.perf_counter()
                ids = {d.id for d in detector.detect(frame.gray)}
                best = min(best, (time.perf_counter() - start) * 1e3)
            ms[name].append(best)
            found[name] += len(ids & frame.truth.keys())
            false[name] += len(ids - frame.truth.keys())
    present = sum(len(f.truth) for f in frames)
    reference = np.array(ms["AprilTag 3, decimate 2"])
    return {
        name: {
            "recall": found[name] / present,
            "false_detections": false[name],
            "ms_per_frame": float(np.median(ms[name])),
            "time_ratio_median": float(np.median(np.array(ms[name]) / reference)),
            "time_ratio_total": float(np.sum(ms[name]) / np.sum(reference)),
        }
        for name in detectors
    }


def second_look_markdown(results: dict[str, dict[str, float]], frames: int, tags: int) -> str:
    lines = [
        f"{frames} frames, {tags} tags; detection only, one thread, best of repeats per frame, interleaved.",
        "",
        "| detector | recall | false | ms/frame (median) | time / decimate 2 (median of frames) | total time ratio |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['recall']:.3f} | {r['false_detections']} | {r['ms_per_frame']:.1f} |"
            f" {r['time_ratio_median']:.3f}x | {r['time_ratio_total']:.3f}x |"
        )
    return "\n".join(lines)


def markdown(results: dict[str, dict[str, float]], frames: int, tags: int) -> str:
    raw_ms = results["raw apriltag-python"]["ms_per_frame"]
    lines = [
        f"{frames} frames, {tags} tags. Translation error relative to range; time = detection + poses, median.",
        "",
        "| method | recall | false | transl. median | transl. p95 | rot. median (deg) | ms/frame | vs raw AT3 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        if r["translation_rel_median"] is None:  # detection only: no poses
            accuracy = "- | - | - | - | -"
        else:
            accuracy = (
                f"{r['recall']:.3f} | {r['false_detections']} | {100 * r['translation_rel_median']:.2f} % |"
                f" {100 * r['translation_rel_p95']:.2f} % | {r['rotation_deg_median']:.2f}"
            )
        lines.append(f"| {name} | {accuracy} | {r['ms_per_frame']:.1f} | {r['ms_per_frame'] / raw_ms:.2f}x |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3, help="time each method this many times per frame (best)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of the markdown table")
    parser.add_argument("--second-look", action="store_true", help="recall and time of the small-tag second look")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    renderer = Renderer(CAMERA)
    rng = np.random.default_rng(args.seed)
    frames = [make_frame(renderer, rng, args.seed * 100000 + i) for i in range(args.frames)]
    tags = sum(len(f.truth) for f in frames)
    if args.second_look:
        results = second_look_recall(frames, args.repeat)
        print(json.dumps(results) if args.json else second_look_markdown(results, len(frames), tags))
        return
    results = evaluate(frames, args.repeat)
    print(json.dumps(results) if args.json else markdown(results, len(frames), tags))


if __name__ == "__main__":
    main()
