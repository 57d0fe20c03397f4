"""Benchmark: the paper's Table III, plain YOLO against the pipeline, over models and seeds (``insitu sim inspect``).

Each run is :func:`sim.inspection_mission.inspect_mission` on a seeded simulated site (30 % of components
missing, three thermostats as look-alike distractors, three wall cracks per storey) with the chosen detector:
``simulated`` (the seeded noise model) or ``yolo`` (the registry's installation model on the rendered frames,
and its wall defects model when trained). Per model the rows sum the seeds: statuses right, ``yolo_only``
false detections and misdetections (the detector alone on the first window at each planned goal) against the
pipeline's, the mean localisation error, and the wall cracks found when the wall defects model ran.
"Right of inspectable" leaves out the items no ground robot's camera can face (``uninspectable``: skylights,
``unreachable`` with the plan's reason ``app.bim.goals.LIES_FLAT``, which is their right answer); "statuses
right" counts every item (an ``unreachable`` one is never right).

    python -m bench.missions [--detector simulated|yolo] [--navigation gateway|placed] [--seeds 0 1 2]
        [--models flat openhouse duplex] [--wall-defects]

Prints one JSON line per run, then the Markdown table with the load average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from app.bim.ifc import read_ifc
from sim.inspection_data import SAMPLE_FLAT
from sim.inspection_mission import YoloDetector, inspect_mission, trained_task_detectors

SHARED_IFC = Path(__file__).resolve().parents[2] / "shared" / "data" / "ifc"
MODELS = {
    "flat": SAMPLE_FLAT,
    "openhouse": SHARED_IFC / "IfcOpenHouse_IFC4.ifc",
    "duplex": SHARED_IFC / "duplex.ifc",
}


def table_row(name: str, runs: list[dict]) -> str:
    """One Markdown row over a model's runs (seeds summed; errors averaged over every localised item)."""
    items = [i for r in runs for i in r["items"]]
    right = sum(i["status"] == i["truth"] for i in items)
    uninspectable = {g for r in runs for g in r.get("uninspectable", [])}
    inspectable = [i for i in items if i["guid"] not in uninspectable]
    inspectable_right = sum(i["status"] == i["truth"] for i in inspectable)
    errors = [i["localisation_error_m"] for i in items if i["localisation_error_m"] is not None]
    yolo = [sum(r["yolo_only"][k] for r in runs) for k in ("false_detections", "misdetections")]
    pipe = [sum(r["pipeline"][k] for r in runs) for k in ("false_detections", "misdetections")]
    statuses = sorted({i["status"] for i in items if i["status"] != i["truth"]})
    cracks = [r["wall_cracks"] for r in runs if "wall_cracks" in r]
    crack_cell = "-"
    if cracks:
        found, seen = sum(c["found"] for c in cracks), sum(c["seen"] for c in cracks)
        crack_cell = f"{found} / {seen} seen, {sum(c['false_findings'] for c in cracks)} false"
    error_cell = f"{100 * np.mean(errors):.2f} cm ({100 * max(errors):.2f}), {len(errors)}" if errors else "-"
    return (
        f"| {name} | {len(items)} | {right} ({', '.join(statuses) or 'none wrong'}) | "
        f"{inspectable_right} / {len(inspectable)} | {yolo[0]} / {yolo[1]} | "
        f"{pipe[0]} / {pipe[1]} | {error_cell} | {crack_cell} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--detector", choices=("simulated", "yolo"), default="yolo")
    parser.add_argument("--navigation", choices=("gateway", "placed"), default="placed")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--models", nargs="+", choices=sorted(MODELS), default=["flat", "openhouse"])
    parser.add_argument(
        "--wall-defects", action="store_true", help="run the trained wall defects model whatever the detector"
    )
    args = parser.parse_args()
    detector = YoloDetector.of_task("installation") if args.detector == "yolo" else None
    tasks = trained_task_detectors() if args.detector == "yolo" or args.wall_defects else None
    load_before, started = os.getloadavg(), time.time()
    rows = []
    for name in args.models:
        building = read_ifc(MODELS[name])
        runs = []
        for seed in args.seeds:
            result = inspect_mission(
                building, seed=seed, detector=detector, navigation=args.navigation, task_detectors=tasks
            )
            print(json.dumps({"model": name, **result}), flush=True)
            runs.append(result)
        rows.append(table_row(name, runs))
    load_after = os.getloadavg()
    print(
        f"\n{args.detector} detector ({detector.kind if detector else 'simulated'}), {args.navigation} navigation, "
        f"seeds {args.seeds}, {time.time() - started:.0f} s; load average {load_before[0]:.1f} before, "
        f"{load_after[0]:.1f} after\n"
    )
    print("| model (seeds summed) | items | statuses right | right of inspectable | `yolo_only` F.D. / M.D. |"
          " pipeline F.D. / M.D. | localisation error mean (max), n | wall cracks found |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
