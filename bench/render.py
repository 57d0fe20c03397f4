"""Benchmark: renderer time per 1280x960 frame for a 50-quad scene on one core (target < 30 ms).

The scene is the first paper's work area as the base camera sees it: floor and wall, the building
marker (4 tags of 276 mm on their boards), five blocks (5 visible faces + 2 tags of 56 mm each) and
five loose 100 mm tags: 50 quads. Frames vary the camera pose slightly. Cases: the distorted camera
with full imaging (exposure, vignetting, defocus, motion blur, noise), the same without imaging
effects, an ideal (undistorted) camera, and BGR output. Reported: CPU time of the rendering thread
(what one core spends, robust to other load on the machine) and wall-clock times.

    python -m bench.render --frames 40
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from app.geometry.transforms import T_from_xyzabc, apply, inv, make_T
from app.vision.bundles import block_marker, building_marker
from app.vision.camera import Camera
from sim.fiducials import bundle_quads, plain_quad, tag_quad
from sim.render import Imaging, Renderer, Scene, TexturedQuad

CAMERA = Camera.from_intrinsics(1050.0, 1040.0, 652.0, 471.0, 1280, 960, dist=(-0.21, 0.06, 0.0008, -0.0006, 0.0))
BLOCK_M = (0.170, 0.070, 0.020)
# The floor is z = 0 (z up); tags lying on it face up, so their z (into the tag) points down.
FACE_UP = np.diag([1.0, -1.0, -1.0])


def block_quads(T_world_block: np.ndarray, grey: int) -> list[TexturedQuad]:
    """The five faces of a block seen from above (not its bottom), its centre at ``T_world_block``."""
    x, y, z = (s / 2 for s in BLOCK_M)
    corners = np.array([[sx * x, sy * y, sz * z] for sz in (1, -1) for sy in (-1, 1) for sx in (-1, 1)])
    # Corners 0-3 top (z = +), 4-7 bottom; each face listed clockwise as seen from outside.
    faces = ((0, 1, 3, 2), (4, 5, 1, 0), (6, 7, 3, 2)[::-1], (4, 0, 2, 6), (1, 5, 7, 3))
    world = apply(T_world_block, corners)
    return [plain_quad(world[list(face)], grey, double_sided=True) for face in faces]


def work_area() -> Scene:
    quads = [
        plain_quad(np.array([[-1, -3, 0], [6, -3, 0], [6, 3, 0], [-1, 3, 0]], float)[::-1], 110, name="floor"),
        plain_quad(np.array([[6, 3, 0], [6, -3, 0], [6, -3, 3], [6, 3, 3]], float), 150, "wall", double_sided=True),
    ]
    quads += bundle_quads(building_marker(), make_T(FACE_UP, (2.0, 0.0, 0.001)))
    for i in range(5):
        T_world_block = T_from_xyzabc((1.4 + 0.25 * i, -0.6 + 0.3 * i, BLOCK_M[2] / 2), (15 * i, 0, 0))
        quads += block_quads(T_world_block, 170)
        marker = block_marker(f"block{i}", (100 + 2 * i, 101 + 2 * i))
        quads += bundle_quads(marker, T_world_block @ make_T(FACE_UP), board_grey=None)
    for i in range(5):
        quads.append(tag_quad(300 + i, 0.1, make_T(FACE_UP, (1.2 + 0.4 * i, 1.0, 0.001))))
    return Scene(quads, 90)


def camera_pose(rng: np.random.Generator) -> np.ndarray:
    """T_camera_world of a camera 1.4 m up at the origin looking along x and down at the work area."""
    forward = np.array([1.0, rng.uniform(-0.05, 0.05), -0.6])
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    T_world_camera = make_T(np.column_stack((right, np.cross(forward, right), forward)), (0.0, 0.0, 1.4))
    return inv(T_world_camera)


def time_case(renderer: Renderer, scene: Scene, imaging: Imaging, channels: int, frames: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    renderer.render(scene, camera_pose(rng), imaging, channels=channels)  # builds the texture levels
    wall, cpu = [], []
    for i in range(frames):
        T = camera_pose(rng)
        start, start_cpu = time.perf_counter(), time.thread_time()
        renderer.render(scene, T, imaging, seed=i, channels=channels)
        cpu.append((time.thread_time() - start_cpu) * 1e3)
        wall.append((time.perf_counter() - start) * 1e3)
    return {
        "cpu_median_ms": float(np.median(cpu)),
        "wall_median_ms": float(np.median(wall)),
        "wall_p95_ms": float(np.percentile(wall, 95)),
        "wall_min_ms": min(wall),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--save", help="write one frame of the scene here (PNG)")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    scene = work_area()
    full = Imaging(exposure=0.9, vignetting=0.3, defocus_sigma_px=0.8, motion_blur_px=3.0, noise_sigma=2.0)
    distorted, ideal = Renderer(CAMERA), Renderer(CAMERA.ideal())
    if args.save:
        cv2.imwrite(args.save, distorted.render(scene, camera_pose(np.random.default_rng(0)), full))
    cases = {
        "distorted, full imaging, gray": time_case(distorted, scene, full, 1, args.frames),
        "distorted, no imaging effects, gray": time_case(distorted, scene, Imaging(), 1, args.frames),
        "ideal camera, full imaging, gray": time_case(ideal, scene, full, 1, args.frames),
        "distorted, full imaging, BGR": time_case(distorted, scene, full, 3, args.frames),
    }
    print(json.dumps({"quads": len(scene.quads), "cases": cases}))


if __name__ == "__main__":
    main()
