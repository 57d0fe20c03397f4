"""The report of one inspection mission: a verdict per checklist item with its evidence, in four forms.

The second paper's supervisor gets, per BIM item, whether it is installed, with the detector's confidence, how
much of the image the item filled (coverage), where the robot localised it and how far that is from the BIM,
when, and the frame it was judged from (its :class:`Evidence`); false detections are listed apart, and
defects, materials and workers' PPE (which the BIM does not hold) come with their positions.
:class:`MissionReport` holds all of it as plain immutable values; the mission runner builds it from the
pipeline's results (:func:`item_report` of an ``ItemVerdict``, :func:`finding_report` of a ``Finding``,
:func:`worker_report` of a ``WorkerPpe``, :meth:`Evidence.of` for the frame and its crop) and the routes serve
it as JSON (:meth:`MissionReport.to_json`, stored as the ``reports`` row's body), CSV, printable HTML, and
BCF 3.0 (:func:`app.inspection.bcf.to_bcfzip`).

JSON keeps every image inline, as standard base64 (RFC 4648 section 4, with padding) of the JPEG bytes, so a
report is one self-contained document that reads back equal (:meth:`MissionReport.from_json`); lengths are in
metres in the building frame, times ISO 8601 with their UTC offset.
"""

from __future__ import annotations

import base64
import binascii
import csv
import html
import io
import math
from collections import Counter
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Annotated, Any

import cv2
import numpy as np
from pydantic import (
    AfterValidator,
    AwareDatetime,
    BeforeValidator,
    ConfigDict,
    Field,
    PlainSerializer,
    TypeAdapter,
    ValidationError,
)

from app.bim.building import Component
from app.core.problems import InputError, InputProblem
from app.inspection.verdicts import ITEM_STATUSES, ItemStatus, ItemVerdict
from app.vision.camera import Camera, json_object

if TYPE_CHECKING:
    from app.inspection.findings import Finding
    from app.inspection.ppe import WorkerPpe

_JPEG_START = b"\xff\xd8"


def _from_base64(value: Any) -> Any:
    """JSON's base64 text to bytes; bytes given in Python pass as they are."""
    if isinstance(value, str):
        try:
            return base64.b64decode(value, validate=True)
        except binascii.Error as exc:
            raise ValueError(f"not base64: {exc}") from None
    return value


def _jpeg_only(value: bytes) -> bytes:
    if not value.startswith(_JPEG_START):
        raise ValueError("not a JPEG image")
    return value


Jpeg = Annotated[
    bytes,
    BeforeValidator(_from_base64),
    AfterValidator(_jpeg_only),
    PlainSerializer(lambda b: base64.b64encode(b).decode("ascii"), return_type=str, when_used="json"),
]
"""JPEG bytes; base64 text in JSON."""

Vec3 = tuple[float, float, float]
BoxPx = tuple[float, float, float, float]  # x1, y1, x2, y2, pixels
Matrix3 = tuple[Vec3, Vec3, Vec3]
Matrix4 = tuple[
    tuple[float, float, float, float],
    tuple[float, float, float, float],
    tuple[float, float, float, float],
    tuple[float, float, float, float],
]
Share = Annotated[float, Field(ge=0.0, le=1.0)]

_CONFIG = ConfigDict(allow_inf_nan=False, extra="forbid")


@dataclass(frozen=True)
class CameraView:
    """The robot camera a frame was taken with: its pose `T_building_camera` (4x4, metres; the optical camera
    frame: x right, y down, z forward) and its intrinsics `K` (3x3, pixels) for a `width` x `height` image."""

    __pydantic_config__ = _CONFIG

    T_building_camera: Matrix4
    K: Matrix3
    width: Annotated[int, Field(gt=0)]
    height: Annotated[int, Field(gt=0)]

    @classmethod
    def of(cls, camera: Camera, T_building_camera: np.ndarray) -> CameraView:
        """The view of `camera` (its K and image size; distortion is not kept) at `T_building_camera`."""
        T = np.asarray(T_building_camera, dtype=float).reshape(4, 4)
        return cls(
            tuple(tuple(float(v) for v in row) for row in T),  # type: ignore[arg-type]
            tuple(tuple(float(v) for v in row) for row in camera.K),  # type: ignore[arg-type]
            int(camera.width),
            int(camera.height),
        )

    @property
    def vertical_fov_deg(self) -> float:
        """The full vertical field of view, 2 atan(h / (2 fy)), in degrees."""
        return math.degrees(2.0 * math.atan(self.height / (2.0 * self.K[1][1])))


@dataclass(frozen=True)
class Evidence:
    """The frame a finding was judged from: its sequence number and capture time, the camera view, the whole
    frame, and, where the detector drew one, the box (pixels) and the crop around it (JPEG)."""

    __pydantic_config__ = _CONFIG

    frame_seq: Annotated[int, Field(ge=0)]
    captured_at: AwareDatetime
    view: CameraView
    frame_jpeg: Jpeg
    box_px: BoxPx | None = None
    crop_jpeg: Jpeg | None = None

    @classmethod
    def of(
        cls,
        frame_seq: int,
        captured_at: datetime,
        camera: Camera,
        T_building_camera: np.ndarray,
        frame_jpeg: bytes,
        box_px: BoxPx | None = None,
    ) -> Evidence:
        """A frame taken by `camera` at `T_building_camera`, with its crop around `box_px` when there is one."""
        crop = crop_jpeg(frame_jpeg, box_px) if box_px is not None else None
        return cls(frame_seq, captured_at, CameraView.of(camera, T_building_camera), frame_jpeg, box_px, crop)


@dataclass(frozen=True)
class ItemReport:
    """One checklist item's verdict (or, in :attr:`MissionReport.false_detections`, one stable box that
    matched no item: `guid` is then the verdict's synthetic key and `ifc_class` the class the detector named).

    `coverage` is the box area over the image area; `position_building_m` the localised box centre and
    `localisation_error_m` its distance to the item's BIM rectangle centre, both None without a detection
    (or for one confirmed in the image alone, the lidar's ray toward it blocked);
    `observed_at` when the verdict was reached (its frame's capture time when it has one); `evidence` the
    frame, None when the robot never saw the item (unreachable).
    """

    __pydantic_config__ = _CONFIG

    guid: str
    ifc_class: str
    name: str
    storey: str | None
    status: ItemStatus
    confidence: Share
    coverage: Share
    position_building_m: Vec3 | None
    localisation_error_m: Annotated[float, Field(ge=0.0)] | None
    reason: str
    observed_at: AwareDatetime
    evidence: Evidence | None = None


@dataclass(frozen=True)
class FindingReport:
    """A defect or material the BIM does not hold (a wall crack, a cement bag), merged across frames and
    visits (:class:`app.inspection.findings.Finding`): its class, mean position and size on the surface, best
    confidence, first and last seen, how many sightings were merged. `key` names it stably within the mission
    (e.g. ``"crack:3"``); `host_guid` is the element it lies on, when known."""

    __pydantic_config__ = _CONFIG

    key: str
    class_name: str
    confidence: Share
    position_building_m: Vec3
    width_m: Annotated[float, Field(ge=0.0)]
    height_m: Annotated[float, Field(ge=0.0)]
    host_guid: str | None
    first_seen_at: AwareDatetime
    last_seen_at: AwareDatetime
    sightings: Annotated[int, Field(ge=1)]
    evidence: Evidence | None = None


@dataclass(frozen=True)
class WorkerPpeReport:
    """One worker seen on site (:class:`app.inspection.ppe.WorkerPpe`): whether a helmet and a vest were seen
    (None: that part of them was not detected), the confidence, where (None: not located) and when."""

    __pydantic_config__ = _CONFIG

    person: int
    helmet: bool | None
    vest: bool | None
    confidence: Share
    position_building_m: Vec3 | None
    observed_at: AwareDatetime
    evidence: Evidence | None = None


@dataclass(frozen=True)
class MissionReport:
    """Everything one inspection mission found, with who, where and when it ran."""

    __pydantic_config__ = _CONFIG

    mission_id: int
    mission_name: str
    site_id: int
    site_name: str
    model_id: int | None
    model_name: str | None  # the IFC file as uploaded
    robot_id: int | None
    robot_name: str | None
    started_at: AwareDatetime
    ended_at: AwareDatetime | None
    items: tuple[ItemReport, ...]
    false_detections: tuple[ItemReport, ...] = ()
    defects: tuple[FindingReport, ...] = ()
    materials: tuple[FindingReport, ...] = ()
    workers: tuple[WorkerPpeReport, ...] = ()

    def counts_by_status(self) -> dict[ItemStatus, int]:
        """How many items (false detections included) have each status, every status listed."""
        counts = Counter(item.status for item in (*self.items, *self.false_detections))
        return {status: counts[status] for status in ITEM_STATUSES}

    def to_json(self) -> dict[str, Any]:
        """The report as a JSON object (images as base64 text), what :meth:`from_json` reads back equal."""
        return _report_adapter.dump_python(self, mode="json")

    @classmethod
    def from_json(cls, source: str | bytes | dict[str, Any]) -> MissionReport:
        """Read a report written by :meth:`to_json`; anything else raises ``InputError`` naming every field."""
        source = json_object(source, "Invalid mission report", "mission_id, items, ...")
        try:
            report = _report_adapter.validate_python(source)
        except ValidationError as exc:
            problems = [InputProblem(error["msg"], tuple(error["loc"])) for error in exc.errors()]
            raise InputError("Invalid mission report", problems) from None
        _check_statuses(report)
        return report

    def to_csv(self) -> str:
        """One RFC 4180 row per checklist item, then one per false detection, under :data:`CSV_COLUMNS`."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\r\n")
        writer.writerow(CSV_COLUMNS)
        for item in (*self.items, *self.false_detections):
            writer.writerow(_csv_row(item))
        return out.getvalue()

    def to_html(self) -> str:
        """A printable, self-contained HTML page: a summary by status, then a section per item with its crop."""
        return _html_report(self)


_report_adapter = TypeAdapter(MissionReport)

CSV_COLUMNS = (
    "guid",
    "ifc_class",
    "name",
    "storey",
    "status",
    "confidence",
    "coverage",
    "x_m",
    "y_m",
    "z_m",
    "localisation_error_m",
    "observed_at",
    "frame_seq",
    "reason",
)
"""The CSV's columns, in this order (positions in the building frame; empty where there is no value)."""


def item_report(
    component: Component, verdict: ItemVerdict, observed_at: datetime, evidence: Evidence | None = None
) -> ItemReport:
    """The report line of one checklist item: the BIM's name for it with the pipeline's verdict on it."""
    if verdict.guid != component.guid:
        raise InputError.at("Verdict of another item", f"verdict for {verdict.guid}", "guid", component.guid)
    return ItemReport(
        guid=component.guid,
        ifc_class=component.ifc_class,
        name=component.name,
        storey=component.storey,
        status=verdict.status,
        confidence=verdict.confidence,
        coverage=verdict.coverage,
        position_building_m=verdict.position_building_m,
        localisation_error_m=verdict.localisation_error_m,
        reason=verdict.reason,
        observed_at=observed_at,
        evidence=evidence,
    )


def finding_report(
    finding: Finding, key: str, evidence: Evidence | None = None, host_guid: str | None = None
) -> FindingReport:
    """The report line of one merged defect or material (its times from UNIX seconds to UTC)."""
    return FindingReport(
        key=key,
        class_name=finding.class_name,
        confidence=finding.confidence,
        position_building_m=finding.position_building_m,
        width_m=finding.width_m,
        height_m=finding.height_m,
        host_guid=host_guid,
        first_seen_at=datetime.fromtimestamp(finding.first_seen_s, UTC),
        last_seen_at=datetime.fromtimestamp(finding.last_seen_s, UTC),
        sightings=finding.sightings,
        evidence=evidence,
    )


def worker_report(
    person: int, worker: WorkerPpe, observed_at: datetime, evidence: Evidence | None = None
) -> WorkerPpeReport:
    """The report line of one worker's PPE; `person` numbers the workers of the mission."""
    return WorkerPpeReport(
        person=person,
        helmet=worker.helmet,
        vest=worker.vest,
        confidence=worker.confidence,
        position_building_m=worker.position_building_m,
        observed_at=observed_at,
        evidence=evidence,
    )


def crop_jpeg(frame_jpeg: bytes, box_px: BoxPx, margin: float = 0.25, quality: int = 90) -> bytes:
    """The part of a frame around a box (x1, y1, x2, y2 pixels), grown by `margin` of its size on each side
    and clipped to the image, as JPEG; a frame that does not decode or a box outside it raises ``InputError``."""
    image = cv2.imdecode(np.frombuffer(frame_jpeg, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError.at("Invalid frame", "not a decodable image", "frame_jpeg")
    x1, y1, x2, y2 = box_px
    grow_x, grow_y = margin * (x2 - x1), margin * (y2 - y1)
    height, width = image.shape[:2]
    left, top = max(0, math.floor(x1 - grow_x)), max(0, math.floor(y1 - grow_y))
    right, bottom = min(width, math.ceil(x2 + grow_x) + 1), min(height, math.ceil(y2 + grow_y) + 1)
    if not (x1 <= x2 and y1 <= y2 and left < right and top < bottom):
        raise InputError.at("Invalid box", f"{list(box_px)} is empty or outside the {width}x{height} frame", "box_px")
    ok, encoded = cv2.imencode(".jpg", image[top:bottom, left:right], [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok, "OpenCV failed to encode a JPEG"
    return encoded.tobytes()


def _check_statuses(report: MissionReport) -> None:
    """Items are checklist items (each once, none a false detection); false detections are only those."""
    problems = []
    seen: set[str] = set()
    for index, item in enumerate(report.items):
        if item.status == "false_detection":
            problems.append(InputProblem("a checklist item cannot be a false detection", ("items", index, "status")))
        if item.guid in seen:
            problems.append(InputProblem(f"item {item.guid} is listed twice", ("items", index, "guid")))
        seen.add(item.guid)
    for index, item in enumerate(report.false_detections):
        if item.status != "false_detection":
            problems.append(InputProblem("must be false_detection", ("false_detections", index, "status")))
    if problems:
        raise InputError("Invalid mission report", problems)


def _csv_row(item: ItemReport) -> list[str]:
    position = item.position_building_m or (None, None, None)
    values = (
        item.guid,
        item.ifc_class,
        item.name,
        item.storey,
        item.status,
        item.confidence,
        item.coverage,
        *position,
        item.localisation_error_m,
        item.observed_at.isoformat(),
        item.evidence.frame_seq if item.evidence else None,
        item.reason,
    )
    return ["" if value is None else str(value) for value in values]


_STATUS_WORDS: dict[ItemStatus, str] = {
    "installed": "Installed",
    "not_installed": "Not installed",
    "false_detection": "False detection",
    "needs_review": "Needs review",
    "unreachable": "Unreachable",
}

_CSS = """
body { font: 11pt/1.35 system-ui, sans-serif; margin: 1.5em; color: #111; }
h1 { font-size: 16pt; margin: 0 0 .3em; } h2 { font-size: 13pt; margin: 1.2em 0 .4em; } h3 { margin: 0 0 .3em; }
table { border-collapse: collapse; margin: .4em 0; } th, td { border: 1px solid #999; padding: 2px 6px; }
th { background: #eee; text-align: left; } td.number { text-align: right; font-variant-numeric: tabular-nums; }
.status { font-weight: bold; } .installed { color: #176b2c; } .not_installed { color: #a11; }
.false_detection { color: #8a4b00; } .needs_review { color: #7a5d00; } .unreachable { color: #555; }
section.finding { border-top: 1px solid #bbb; padding: .5em 0; display: flex; gap: 1em; }
section.finding img { max-width: 6cm; max-height: 6cm; border: 1px solid #999; }
.no-image { width: 6cm; color: #777; font-style: italic; }
@page { size: A4; margin: 15mm; }
@media print { body { margin: 0; } section.finding, table { break-inside: avoid; } h2 { break-after: avoid; } }
"""


def _html_report(report: MissionReport) -> str:
    e = html.escape
    ended = report.ended_at.isoformat() if report.ended_at else "not ended"
    counts = report.counts_by_status()
    summary = "".join(
        f'<tr><td class="status {status}">{_STATUS_WORDS[status]}</td><td class="number">{count}</td></tr>'
        for status, count in counts.items()
    )
    for what, found in (("Defects", report.defects), ("Materials", report.materials), ("Workers", report.workers)):
        summary += f'<tr><td>{what}</td><td class="number">{len(found)}</td></tr>'
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8" />',
        f"<title>Inspection report: {e(report.mission_name)}</title><style>{_CSS}</style></head><body>",
        f"<h1>Inspection report: {e(report.mission_name)}</h1>",
        "<table><tbody>",
        f"<tr><th>Mission</th><td>{e(report.mission_name)} (#{report.mission_id})</td></tr>",
        f"<tr><th>Site</th><td>{e(report.site_name)} (#{report.site_id})</td></tr>",
        f"<tr><th>BIM model</th><td>{_named(report.model_name, report.model_id)}</td></tr>",
        f"<tr><th>Robot</th><td>{_named(report.robot_name, report.robot_id)}</td></tr>",
        f"<tr><th>Started</th><td>{e(report.started_at.isoformat())}</td></tr>",
        f"<tr><th>Ended</th><td>{e(ended)}</td></tr>",
        "</tbody></table>",
        "<h2>Summary</h2>",
        f"<table><thead><tr><th>Status</th><th>Count</th></tr></thead><tbody>{summary}</tbody></table>",
        "<h2>Checklist items</h2>",
        *(_item_section(item) for item in report.items),
    ]
    sections = (
        ("False detections", [_item_section(item) for item in report.false_detections]),
        ("Defects", [_finding_section(finding) for finding in report.defects]),
        ("Materials", [_finding_section(finding) for finding in report.materials]),
        ("Workers' PPE", [_worker_section(worker) for worker in report.workers]),
    )
    for title, found in sections:
        if found:
            parts += [f"<h2>{title}</h2>", *found]
    parts.append("</body></html>")
    return "\n".join(parts)


def _named(name: str | None, row_id: int | None) -> str:
    if name is None and row_id is None:
        return "none"
    return html.escape(name or "") + (f" (#{row_id})" if row_id is not None else "")


def _section(anchor: str, title: str, rows: list[tuple[str, Any]], evidence: Evidence | None) -> str:
    """One finding: its image (the crop, else the whole frame) beside a table of its values."""
    if evidence is None:
        image = '<div class="no-image">not seen</div>'
    else:
        what = "crop of frame" if evidence.crop_jpeg else "frame"
        source = base64.b64encode(evidence.crop_jpeg or evidence.frame_jpeg).decode("ascii")
        image = f'<img src="data:image/jpeg;base64,{source}" alt="{what} {evidence.frame_seq}" />'
        rows = [*rows, ("Frame", evidence.frame_seq)]
    cells = "".join(f"<tr><th>{key}</th><td>{html.escape(str(value))}</td></tr>" for key, value in rows)
    return (
        f'<section class="finding" id="{html.escape(anchor)}">{image}<div><h3>{title}</h3>'
        f"<table><tbody>{cells}</tbody></table></div></section>"
    )


def _position(position: Vec3 | None) -> str:
    return "not localised" if position is None else "(" + ", ".join(f"{v:.3f}" for v in position) + ") m"


def _item_section(item: ItemReport) -> str:
    error = "n/a" if item.localisation_error_m is None else f"{item.localisation_error_m * 100:.1f} cm"
    rows: list[tuple[str, Any]] = [
        ("IfcGuid" if item.status != "false_detection" else "Key", item.guid),
        ("Class", item.ifc_class),
        ("Storey", item.storey or "unknown"),
        ("Confidence", f"{item.confidence:.2f}"),
        ("Coverage", f"{item.coverage * 100:.1f} %"),
        ("Position", _position(item.position_building_m)),
        ("Error against the BIM", error),
        ("Time", item.observed_at.isoformat()),
        ("Reason", item.reason),
    ]
    status = f'<span class="status {item.status}">{_STATUS_WORDS[item.status]}</span>'
    return _section(f"item-{item.guid}", f"{html.escape(item.name or item.ifc_class)}: {status}", rows, item.evidence)


def _finding_section(finding: FindingReport) -> str:
    rows: list[tuple[str, Any]] = [
        ("Key", finding.key),
        ("Confidence", f"{finding.confidence:.2f}"),
        ("Position", _position(finding.position_building_m)),
        ("Size", f"{finding.width_m:.3f} x {finding.height_m:.3f} m"),
        ("On element", finding.host_guid or "unknown"),
        ("First seen", finding.first_seen_at.isoformat()),
        ("Last seen", finding.last_seen_at.isoformat()),
        ("Sightings merged", finding.sightings),
    ]
    return _section(f"finding-{finding.key}", html.escape(finding.class_name), rows, finding.evidence)


def _worn(value: bool | None) -> str:
    return "unknown" if value is None else ("present" if value else "missing")


def _worker_section(worker: WorkerPpeReport) -> str:
    rows: list[tuple[str, Any]] = [
        ("Helmet", _worn(worker.helmet)),
        ("Vest", _worn(worker.vest)),
        ("Confidence", f"{worker.confidence:.2f}"),
        ("Position", _position(worker.position_building_m)),
        ("Time", worker.observed_at.isoformat()),
    ]
    return _section(f"worker-{worker.person}", f"Worker {worker.person}", rows, worker.evidence)
