"""Benchmark: extrinsic calibration with a small marker, the paper's way and with the tags' edges aligned.

A 4-tag marker of 60 mm tags, 140 mm across (``SMALL_MARKER``), about 1.1 m from a fixed 1280x960 camera with
barrel distortion (sensor noise 2 grey levels, defocus 1 px), its 16 corners pinpointed by the robot to 0.2 mm
per axis. Each seeded case draws calibration placements over the view (tilted up to 40 degrees) and a
validation placement at least 0.35 m from the first; the validation residual is the paper's eq. 2 there,
``error`` the RMS distance between the validation marker's corners and where the calibration maps the camera's
true view of them (no validation noise). Compared:

- ``paper``: the detector's corners, homography then reprojection refinement, ``inv(T_camera_marker @
  T_marker_base)`` (``align=False``; what plain OpenCV gives); ``aligned``: the corners from the alignment of
  every edge of the tags (``app.vision.marker_alignment``, the default);
- one placement with each corner pinpointed once or 4 times (``touches``), three placements adjusted together;
- the one-placement error split: ``exact pinpoints`` (the image's error alone: the true ``T_marker_base``),
  ``exact image`` (the pinpoints' alone: the true ``T_camera_marker``), and ``true extrinsics`` (the
  validation's own floor, with aligned corners).

``--pinpoint-bound`` gives the residual one placement would have with an exact image, over 15 x ``--cases``
placements and 20 pinpoint draws each (no rendering): the pinpoints' share alone.

    python -m bench.calibration --cases 20
    python -m bench.calibration --cases 20 --pinpoint-bound
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from app.geometry.registration import register_points
from app.geometry.transforms import T_from_xyzabc, apply, inv
from app.vision.bundles import tag_grid
from app.vision.extrinsics import (
    MarkerPlacement,
    calibrate_extrinsics_placements,
    observe_marker,
    validation_residual_mm,
)
from app.vision.tags import TagDetector
from bench.render import CAMERA
from sim.fiducials import bundle_quads
from sim.render import Imaging, Renderer, Scene

SMALL_MARKER = tag_grid("small-marker", 2, 2, 0.06, 0.08)
SMALL_CORNERS = np.vstack([t.corners_bundle() for t in SMALL_MARKER.tags])
T_BASE_CAMERA = T_from_xyzabc((0.2, 0.1, 0.8), (-90, 0, -110))
IMAGING = Imaging(noise_sigma=2.0, defocus_sigma_px=1.0)
PINPOINT_SIGMA_M = 2e-4
MIN_VALIDATION_DISTANCE_M = 0.35
CALIBRATION_PLACEMENTS = 3


def marker_image(renderer: Renderer, T_base_marker: np.ndarray, seed: int) -> np.ndarray:
    """What the camera at ``T_BASE_CAMERA`` sees of ``SMALL_MARKER`` at ``T_base_marker``."""
    scene = Scene(bundle_quads(SMALL_MARKER, T_base_marker), 90)
    return renderer.render(scene, inv(T_BASE_CAMERA), IMAGING, seed)


def pinpoints(T_base_marker: np.ndarray, rng: np.random.Generator, touches: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``(X_base, X_marker)``: each of the marker's 16 corners pinpointed ``touches`` times, ``PINPOINT_SIGMA_M``
    per axis each time."""
    X_marker = np.tile(SMALL_CORNERS, (touches, 1))
    return apply(T_base_marker, X_marker) + rng.normal(0, PINPOINT_SIGMA_M, X_marker.shape), X_marker


def pinpointed(
    T_base_marker: np.ndarray, image: np.ndarray, rng: np.random.Generator, touches: int = 1
) -> MarkerPlacement:
    """The placement seen in ``image`` with its corners pinpointed as ``pinpoints`` does."""
    return MarkerPlacement(image, *pinpoints(T_base_marker, rng, touches))


def error_at_mm(T_base_camera: np.ndarray, T_base_marker: np.ndarray) -> float:
    """RMS distance (mm) between the marker's corners at ``T_base_marker`` and where ``T_base_camera`` maps
    them from the camera's true view of them."""
    truth = apply(T_base_marker, SMALL_CORNERS)
    mapped = apply(T_base_camera @ inv(T_BASE_CAMERA), truth)
    return float(np.sqrt(np.mean(np.sum((mapped - truth) ** 2, axis=1)))) * 1e3


def _random_T_camera_marker(rng: np.random.Generator) -> np.ndarray:
    xyz = (rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(1.05, 1.15))
    return T_from_xyzabc(xyz, tuple(rng.uniform(-40, 40, 3)))


def run_case(renderer: Renderer, seed: int) -> dict[str, tuple[float, float, float]]:
    """``{method: (residual_mm, error_mm, calibration ms)}`` of one seeded case (ms 0 where not timed)."""
    rng = np.random.default_rng(seed)
    T_camera_markers = [_random_T_camera_marker(rng) for _ in range(CALIBRATION_PLACEMENTS)]
    T_camera_validation = _random_T_camera_marker(rng)
    while np.linalg.norm(T_camera_validation[:3, 3] - T_camera_markers[0][:3, 3]) < MIN_VALIDATION_DISTANCE_M:
        T_camera_validation = _random_T_camera_marker(rng)
    T_base_markers = [T_BASE_CAMERA @ T for T in T_camera_markers]
    T_base_validation = T_BASE_CAMERA @ T_camera_validation
    images = [marker_image(renderer, T, seed * 10 + i) for i, T in enumerate(T_base_markers)]
    validation = pinpointed(T_base_validation, marker_image(renderer, T_base_validation, seed * 10 + 9), rng)
    once = [pinpointed(T, image, rng) for T, image in zip(T_base_markers, images, strict=True)]
    four_times = pinpointed(T_base_markers[0], images[0], rng, touches=4)
    detector = TagDetector()

    def residual_mm(T: np.ndarray, align: bool) -> float:
        X_base, X_marker = validation.X_base, validation.X_marker
        return validation_residual_mm(validation.gray, CAMERA, T, SMALL_MARKER, X_base, X_marker, detector, align)

    out = {}
    for align, name in ((False, "paper"), (True, "aligned")):
        for label, placements in (
            ("1 placement", once[:1]),
            ("1 placement, 4 touches", [four_times]),
            (f"{CALIBRATION_PLACEMENTS} placements", once),
        ):
            start = time.perf_counter()
            T = calibrate_extrinsics_placements(placements, CAMERA, SMALL_MARKER, detector, align).T_base_camera
            ms = (time.perf_counter() - start) * 1e3
            out[f"{name}, {label}"] = (residual_mm(T, align), error_at_mm(T, T_base_validation), ms)
    T_marker_base = register_points(once[0].X_base, once[0].X_marker).T_to_from
    splits = {
        (f"{name}, 1 placement, exact pinpoints", align): inv(
            observe_marker(images[0], CAMERA, SMALL_MARKER, detector, align).T_camera_marker @ inv(T_base_markers[0])
        )
        for align, name in ((False, "paper"), (True, "aligned"))
    }
    splits[("exact image, 1 placement", True)] = inv(T_camera_markers[0] @ T_marker_base)
    splits[("true extrinsics", True)] = T_BASE_CAMERA
    for (name, align), T in splits.items():
        out[name] = (residual_mm(T, align), error_at_mm(T, T_base_validation), 0.0)
    return out


def pinpoint_bound(rng: np.random.Generator, geometries: int, draws: int, touches: int) -> dict[str, float]:
    """The validation residual (eq. 2) one placement gives with an exact image, over random placements (as
    ``run_case`` draws them) and pinpoint noise: what no image can improve on. No rendering: the camera's
    view of both placements is exact, the calibration's ``T_marker_base`` and the validation's ``X_base``
    carry the pinpoint noise."""
    residuals = []
    for _ in range(geometries):
        T_camera_marker, T_camera_validation = _random_T_camera_marker(rng), _random_T_camera_marker(rng)
        while np.linalg.norm(T_camera_validation[:3, 3] - T_camera_marker[:3, 3]) < MIN_VALIDATION_DISTANCE_M:
            T_camera_validation = _random_T_camera_marker(rng)
        X_validation = apply(T_camera_validation, SMALL_CORNERS)
        for _ in range(draws):
            T_marker_base = register_points(*pinpoints(T_BASE_CAMERA @ T_camera_marker, rng, touches)).T_to_from
            X_base, _ = pinpoints(T_BASE_CAMERA @ T_camera_validation, rng)
            mapped = apply(inv(T_camera_marker @ T_marker_base), X_validation)
            residuals.append(np.sqrt(np.mean(np.sum((mapped - X_base) ** 2, axis=1))) * 1e3)
    r = np.array(residuals)
    return {
        "residual_mm_mean": float(r.mean()),
        "residual_mm_p95": float(np.percentile(r, 95)),
        "over_0_9_mm": float(np.mean(r >= 0.9)),
        "over_1_0_mm": float(np.mean(r >= 1.0)),
    }


def summarise(cases: list[dict[str, tuple[float, float, float]]]) -> dict[str, dict[str, float]]:
    results = {}
    for name in cases[0]:
        values = np.array([case[name] for case in cases])
        residual, error, ms = values.T
        results[name] = {
            "residual_mm_mean": float(residual.mean()),
            "residual_mm_max": float(residual.max()),
            "over_0_9_mm": float(np.mean(residual >= 0.9)),
            "error_mm_rms": float(np.sqrt(np.mean(error**2))),
            "error_mm_max": float(error.max()),
            "ms_per_calibration": float(np.median(ms)),
        }
    return results


def markdown(results: dict[str, dict[str, float]], cases: int) -> str:
    lines = [
        f"| method ({cases} cases) | residual (eq. 2) mean / max (mm) | >= 0.9 mm | error rms / max (mm) | ms |",
        "|---|---|---|---|---|",
    ]
    for name, r in results.items():
        ms = f"{r['ms_per_calibration']:.0f}" if r["ms_per_calibration"] else "-"
        lines.append(
            f"| {name} | {r['residual_mm_mean']:.2f} / {r['residual_mm_max']:.2f} | {100 * r['over_0_9_mm']:.0f} % |"
            f" {r['error_mm_rms']:.2f} / {r['error_mm_max']:.2f} | {ms} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print JSON instead of the markdown table")
    parser.add_argument(
        "--pinpoint-bound", action="store_true", help="only the exact-image residual of one placement, no rendering"
    )
    args = parser.parse_args()
    if args.pinpoint_bound:
        rng = np.random.default_rng(args.seed)
        bounds = {f"{k} touches": pinpoint_bound(rng, 15 * args.cases, 20, k) for k in (1, 4)}
        print(json.dumps(bounds))
        return
    cv2.setNumThreads(1)
    renderer = Renderer(CAMERA)
    cases = [run_case(renderer, args.seed * 1000 + i) for i in range(args.cases)]
    results = summarise(cases)
    print(json.dumps(results) if args.json else markdown(results, args.cases))


if __name__ == "__main__":
    main()
