"""A mission report with every kind of finding, built the way the mission runner builds one.

Five checklist items (one per status but false_detection, two of them not installed), a false detection, two
defects (one on a known wall), a material and a worker, from the pipeline's own types; frames are drawn
JPEGs, the camera looks at the items from a yawed, slightly tilted pose, so every number a test reads back is
known.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from app.bim.building import Component
from app.inspection.findings import Finding
from app.inspection.ppe import WorkerPpe
from app.inspection.report import Evidence, ItemReport, MissionReport, finding_report, item_report, worker_report
from app.inspection.verdicts import ItemVerdict
from app.vision.camera import Camera

CAMERA = Camera.from_intrinsics(fx=910.0, fy=905.0, cx=641.5, cy=478.0, width=1280, height=960)
STARTED_AT = datetime(2026, 12, 17, 9, 0, tzinfo=UTC)
WALL_GUID = "3cUkl32yn9qRSPvBJVyWYp"
MISSING_GUIDS = ("1hOSvn6df7F8_7GcBWlRGQ", "0tA4DSHd50le6Ov9Yu0I9X")


def camera_pose(position_m: tuple[float, float, float], yaw_deg: float) -> np.ndarray:
    """T_building_camera of a camera at `position_m` looking horizontally along yaw, pitched down 4 degrees."""
    # the optical frame looking along building +x: z forward = +x, y down = -z, x right = -y
    R_level = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    R = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix() @ R_level
    R = R @ Rotation.from_euler("x", -4.0, degrees=True).as_matrix()  # camera x: tilt the optical axis down
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, position_m
    return T


def frame_jpeg(seed: int) -> bytes:
    """A 1280 x 960 frame with its number written on it and a rectangle where the item would be."""
    image = np.full((CAMERA.height, CAMERA.width, 3), 180, np.uint8)
    cv2.putText(image, f"frame {seed}", (40, 120), cv2.FONT_HERSHEY_SIMPLEX, 3.0, (20, 20, 20), 5)
    cv2.rectangle(image, (500, 300), (780, 760), (40, 90, 200), -1)
    ok, encoded = cv2.imencode(".jpg", image)
    assert ok
    return encoded.tobytes()


def evidence(seq: int, box_px: tuple[float, float, float, float] | None, yaw_deg: float) -> Evidence:
    pose = camera_pose((2.0 + 0.1 * seq, 1.5, 1.2), yaw_deg)
    return Evidence.of(seq, STARTED_AT + timedelta(seconds=seq), CAMERA, pose, frame_jpeg(seq), box_px)


def component(guid: str, ifc_class: str, name: str) -> Component:
    return Component(guid, ifc_class, name, "Level 1", np.array([4.0, 1.5, 0.0]), 0.9, 2.1, 0.1, np.array([-1.0, 0, 0]))


def sample_report() -> MissionReport:
    """The report of a finished mission on the demo site."""
    cases = [  # (component, status, box, camera yaw in degrees)
        (component("2O2Fr$t4X7Zf8NOew3FLOH", "IfcDoor", "Door D1"), "installed", (500.0, 300.0, 780.0, 760.0), 10.0),
        (component(MISSING_GUIDS[0], "IfcWindow", 'Window "W2" <south>'), "not_installed", None, 35.0),
        (component(MISSING_GUIDS[1], "IfcFlowTerminal", "Outlet, kitchen"), "not_installed", None, -20.0),
        (component("1Xq6hjcRLEsuTvXwDrtBqa", "IfcWindow", "Window W3"), "needs_review", (20.0, 10.0, 90.0, 80.0), 5.0),
        (component("0Fm$7Vq9T3XBw5kz6RzB1c", "IfcDoor", "Door D4"), "unreachable", None, 0.0),
    ]
    items = []
    for seq, (part, status, box, yaw) in enumerate(cases, start=1):
        detected = box is not None
        verdict = ItemVerdict(
            guid=part.guid,
            status=status,
            confidence=0.87 if detected else 0.0,
            coverage=(box[2] - box[0]) * (box[3] - box[1]) / (CAMERA.width * CAMERA.height) if box else 0.0,
            position_building_m=(4.01, 1.49, 1.06) if detected else None,
            localisation_error_m=0.0173 if detected else None,
            box_px=box,
            frame_seq=seq if status != "unreachable" else None,
            reason=f"{status} at its goal point",
        )
        seen = evidence(seq, box, yaw) if status != "unreachable" else None
        observed_at = seen.captured_at if seen else STARTED_AT + timedelta(minutes=9)
        items.append(item_report(part, verdict, observed_at, seen))
    false_detection = ItemReport(
        guid="false:door:1",
        ifc_class="door",
        name="",
        storey="Level 1",
        status="false_detection",
        confidence=0.61,
        coverage=0.05,
        position_building_m=(6.2, 0.4, 1.0),
        localisation_error_m=None,
        reason="a stable box matching no checklist item",
        observed_at=STARTED_AT + timedelta(seconds=7),
        evidence=evidence(7, (100.0, 200.0, 300.0, 500.0), 60.0),
    )

    def seconds(delta_s: float) -> float:
        return (STARTED_AT + timedelta(seconds=delta_s)).timestamp()

    crack = Finding("crack", (5.5, 0.0, 1.4), 0.02, 0.45, 0.74, 8, seconds(8), seconds(30), 6)
    tile = Finding("tile defect", (7.0, 2.0, 0.0), 0.3, 0.3, 0.55, 9, seconds(40), seconds(40), 1)
    bag = Finding("cement bag", (1.0, 4.0, 0.2), 0.5, 0.4, 0.9, 11, seconds(50), seconds(55), 3)
    defects = (
        finding_report(crack, "crack:1", evidence(8, (600.0, 100.0, 640.0, 600.0), -45.0), host_guid=WALL_GUID),
        finding_report(tile, "tile defect:2", evidence(9, (300.0, 700.0, 500.0, 900.0), 90.0)),
    )
    materials = (finding_report(bag, "cement bag:1", evidence(11, (100.0, 600.0, 400.0, 900.0), 180.0)),)
    worker = WorkerPpe(
        (800.0, 200.0, 1000.0, 900.0), helmet=True, vest=False, confidence=0.8, position_building_m=(3.0, 3.0, 0.0)
    )
    seen = evidence(10, worker.box_px, 0.0)
    workers = (worker_report(1, worker, seen.captured_at, seen),)
    return MissionReport(
        mission_id=42,
        mission_name="Level 1 & doors",
        site_id=3,
        site_name="demo",
        model_id=7,
        model_name="sample-flat.ifc",
        robot_id=5,
        robot_name="scout-1",
        started_at=STARTED_AT,
        ended_at=STARTED_AT + timedelta(minutes=10),
        items=tuple(items),
        false_detections=(false_detection,),
        defects=defects,
        materials=materials,
        workers=workers,
    )
