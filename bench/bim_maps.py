"""Benchmark: occupancy maps per storey, the GLB scene, and views of the simulated site, on three models.

For every storey of the sample flat, duplex and IfcOpenHouse: the time `occupancy_grid` takes at 5 cm
(doors open; best of 3), its size and occupied share; the time `building_glb` takes and its size; and, on
the storey with the most components, `bim_world` built once and one view per component from 2 m in front of
it at the Scout camera's height (1 m): `render_view` and `project_components` per frame (median). The IFC
import is not included.

    python -m bench.bim_maps

Prints one JSON line per model.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np

from app.bim.ifc import read_ifc
from app.bim.maps import occupancy_grid
from app.bim.scene import building_glb
from app.geometry.transforms import make_T
from app.vision.camera import Camera
from sim.bim_world import bim_world, project_components, render_view, site_truth
from sim.render import Imaging

ROOT = Path(__file__).resolve().parents[1]
MODELS = {
    "sample-flat": ROOT / "examples" / "sample-flat.ifc",
    "duplex": ROOT.parent / "shared" / "data" / "ifc" / "duplex.ifc",
    "IfcOpenHouse": ROOT.parent / "shared" / "data" / "ifc" / "IfcOpenHouse_IFC4.ifc",
}
CAMERA = Camera.from_intrinsics(915.0, 915.0, 639.5, 359.5, 1280, 720)  # 70 degrees across
IMAGING = Imaging(vignetting=0.15, defocus_sigma_px=0.6, noise_sigma=2.0)


def _best_of(repeats: int, run) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = run()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _looking_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return make_T(np.column_stack([right, np.cross(forward, right), forward]), eye)


def measure(path: Path) -> dict:
    building = read_ifc(path)
    maps = []
    for storey in building.storeys:
        seconds, grid = _best_of(3, lambda s=storey.name: occupancy_grid(building, s))
        maps.append(
            {
                "storey": storey.name,
                "cells": grid.occupied.size,
                "occupied_share": round(float(grid.occupied.mean()), 3),
                "ms": round(1000 * seconds, 1),
            }
        )
    glb_s, glb = _best_of(1, lambda: building_glb(building))
    storey = max(building.storeys, key=lambda s: sum(c.storey == s.name for c in building.components))
    components = [c for c in building.components if c.storey == storey.name]
    t0 = time.perf_counter()
    world = bim_world(building, storey.name, site_truth(building, storey.name, seed=0))
    world_s = time.perf_counter() - t0
    render_s, project_s = [], []
    for k, component in enumerate(components):
        target = component.position + np.array([0.0, 0.0, component.height_m / 2])
        eye = component.position + component.normal * 2.0
        eye[2] = storey.elevation_m + 1.0
        T = _looking_at(eye, target)
        render_s.append(_best_of(1, lambda T=T, k=k: render_view(world, CAMERA, T, imaging=IMAGING, seed=k))[0])
        project_s.append(_best_of(1, lambda T=T: project_components(world, CAMERA, T))[0])
    return {
        "model": path.stem,
        "elements": len(building.elements),
        "triangles": int(sum(len(e.faces) for e in building.elements)),
        "maps_5cm": maps,
        "glb_ms": round(1000 * glb_s, 1),
        "glb_bytes": len(glb),
        "world": {"storey": storey.name, "quads": len(world.scene.quads), "build_ms": round(1000 * world_s)},
        "views": len(components),
        "render_ms_median": round(1000 * statistics.median(render_s)) if render_s else None,
        "project_ms_median": round(1000 * statistics.median(project_s)) if project_s else None,
    }


def main() -> None:
    for path in MODELS.values():
        if path.is_file():
            print(json.dumps(measure(path)), flush=True)


if __name__ == "__main__":
    main()
