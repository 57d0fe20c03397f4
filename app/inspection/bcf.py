"""A mission report as BCF 3.0: an issue per missing item or defect, opened at the robot camera's real view.

BIM tools (Revit, Solibri, BIMcollab, BlenderBIM) read BCF 3.0 zips: each topic is an issue with a viewpoint
that selects the item's IfcGuid and places a perspective camera where the robot's camera was, so the tool
opens the model at the view the robot took, beside the frame itself as the snapshot (tools refuse viewpoints
without one). Topics are made for ``not_installed`` items and for defects; their GUIDs derive from the mission
and the item (or defect key), so exporting the same mission again gives the same topics.

The XML comes from bcf-client's classes generated from the buildingSMART schemas (``bcf.v3.model``) and its
serializer; the zip is packed here, in memory. Layout (BCF 3.0): ``bcf.version``, ``extensions.xml`` (the
topic types, statuses, labels and users the topics use), ``project.bcfp``, and per topic
``<topic guid>/markup.bcf``, ``viewpoint.bcfv``, ``snapshot.png``.

Camera: ``CameraViewPoint`` is the camera centre, ``CameraDirection`` the optical axis (camera z) and
``CameraUpVector`` camera -y (image up), all from ``T_building_camera``; ``FieldOfView`` is the vertical
2 atan(h / (2 fy)) in degrees and ``AspectRatio`` w fy / (h fx), the ratio of the view's half-tangents
(w / h for square pixels). A principal point off the image centre and lens distortion are not expressible
in BCF and are dropped.
"""

from __future__ import annotations

import io
import re
import uuid
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import datetime

import bcf.v3.model as mdl
import cv2
import numpy as np
from bcf.xml_parser import XmlParserSerializer
from xsdata.models.datatype import XmlDateTime

from app.core.problems import InputError
from app.inspection.report import CameraView, Evidence, FindingReport, ItemReport, MissionReport

BCF_VERSION = "3.0"
TOPIC_STATUS = "Open"
MISSING_TOPIC = "Missing component"
DEFECT_TOPIC = "Defect"
VIEWPOINT_FILE = "viewpoint.bcfv"
SNAPSHOT_FILE = "snapshot.png"
SNAPSHOT_MAX_PX = 1500  # BCF 3.0: a snapshot's longer side should not exceed 1500 pixels
_TOPIC_NAMESPACE = uuid.UUID("6f1c2b8e-4d0a-5b8e-9a51-1b7f3c2d9e40")  # insitu's BCF topics
_IFC_GUID = re.compile(r"[0-9A-Za-z_$]{22}")  # an IFC GlobalId, as BCF's Component/@IfcGuid takes it


@dataclass(frozen=True)
class _Issue:
    """What one topic says: its key within the mission, words, type, labels, selection and frame."""

    key: str
    title: str
    description: str
    topic_type: str
    labels: tuple[str, ...]
    selected_guids: tuple[str, ...]
    created_at: datetime
    evidence: Evidence | None


def to_bcfzip(report: MissionReport) -> bytes:
    """The BCF 3.0 zip (``.bcfzip``) of a report: one topic per ``not_installed`` item and per defect."""
    xml = XmlParserSerializer()
    issues = list(_issues(report))
    author = _author(report)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as bcfzip:
        bcfzip.writestr("bcf.version", xml.serialize(mdl.Version(version_id=BCF_VERSION)))
        bcfzip.writestr("extensions.xml", xml.serialize(_extensions(issues, author)))
        project_id = str(uuid.uuid5(_TOPIC_NAMESPACE, f"site:{report.site_id}"))  # one project per site
        project = mdl.Project(name=report.site_name, project_id=project_id)
        bcfzip.writestr("project.bcfp", xml.serialize(mdl.ProjectInfo(project=project)))
        for issue in issues:
            topic_guid = str(_guid(report, issue.key))
            viewpoints = None
            if issue.evidence is not None:
                viewpoint_guid = str(_guid(report, issue.key + ":viewpoint"))
                visinfo = _visualization_info(viewpoint_guid, issue.selected_guids, issue.evidence.view)
                bcfzip.writestr(f"{topic_guid}/{VIEWPOINT_FILE}", xml.serialize(visinfo))
                bcfzip.writestr(f"{topic_guid}/{SNAPSHOT_FILE}", snapshot_png(issue.evidence.frame_jpeg))
                viewpoint = mdl.ViewPoint(viewpoint=VIEWPOINT_FILE, snapshot=SNAPSHOT_FILE, guid=viewpoint_guid)
                viewpoints = mdl.TopicViewpoints(view_point=[viewpoint])
            markup = mdl.Markup(header=_header(report), topic=_topic(topic_guid, issue, author, viewpoints))
            bcfzip.writestr(f"{topic_guid}/markup.bcf", xml.serialize(markup))
    return out.getvalue()


def perspective_camera(view: CameraView) -> mdl.PerspectiveCamera:
    """BCF's camera at a robot camera's pose and field of view (see the module's docstring)."""
    T = np.asarray(view.T_building_camera, dtype=float)
    K = np.asarray(view.K, dtype=float)
    if not np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError.at("Invalid camera view", "must be a rigid transform", "T_building_camera")
    centre, forward, up = T[:3, 3], T[:3, 2], -T[:3, 1]
    return mdl.PerspectiveCamera(
        camera_view_point=mdl.Point(x=float(centre[0]), y=float(centre[1]), z=float(centre[2])),
        camera_direction=mdl.Direction(x=float(forward[0]), y=float(forward[1]), z=float(forward[2])),
        camera_up_vector=mdl.Direction(x=float(up[0]), y=float(up[1]), z=float(up[2])),
        field_of_view=view.vertical_fov_deg,
        aspect_ratio=(view.width * K[1, 1]) / (view.height * K[0, 0]),
    )


def snapshot_png(frame_jpeg: bytes) -> bytes:
    """A frame as the topic's PNG snapshot, scaled down to at most :data:`SNAPSHOT_MAX_PX` on its longer side."""
    image = cv2.imdecode(np.frombuffer(frame_jpeg, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError.at("Invalid frame", "not a decodable image", "frame_jpeg")
    scale = SNAPSHOT_MAX_PX / max(image.shape[:2])
    if scale < 1.0:
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    ok, encoded = cv2.imencode(".png", image)
    assert ok, "OpenCV failed to encode a PNG"
    return encoded.tobytes()


def _issues(report: MissionReport) -> Iterator[_Issue]:
    for item in report.items:
        if item.status == "not_installed":
            yield _missing_issue(item)
    for defect in report.defects:
        yield _defect_issue(defect)


def _missing_issue(item: ItemReport) -> _Issue:
    label = f"{item.ifc_class} {item.name}".strip()
    selectable = _IFC_GUID.fullmatch(item.guid) is not None
    lines = [
        f"{label} ({item.guid}) was not found installed by the inspection robot."
        + ("" if selectable else " Its GUID is no IfcGuid, so the viewpoint selects nothing."),
        f"Storey: {item.storey or 'unknown'}.",
        f"Reason: {item.reason}",
        f"Detector confidence {item.confidence:.2f}, coverage {item.coverage * 100:.1f} %.",
    ]
    if item.evidence is not None:
        lines.append(f"Seen from frame {item.evidence.frame_seq} at {item.evidence.captured_at.isoformat()}.")
    return _Issue(
        key=f"item:{item.guid}",
        title=f"Not installed: {label}",
        description="\n".join(lines),
        topic_type=MISSING_TOPIC,
        labels=tuple(dict.fromkeys(x for x in ("not_installed", item.ifc_class, item.storey) if x and x.strip())),
        selected_guids=(item.guid,) if selectable else (),
        created_at=item.observed_at,
        evidence=item.evidence,
    )


def _defect_issue(defect: FindingReport) -> _Issue:
    x, y, z = defect.position_building_m
    lines = [
        f"{defect.class_name} at ({x:.3f}, {y:.3f}, {z:.3f}) m in the building frame, "
        f"{defect.width_m:.3f} x {defect.height_m:.3f} m.",
        f"Detector confidence {defect.confidence:.2f}, merged from {defect.sightings} sighting(s) between "
        f"{defect.first_seen_at.isoformat()} and {defect.last_seen_at.isoformat()}.",
    ]
    host = defect.host_guid
    return _Issue(
        key=f"defect:{defect.key}",
        title=f"Defect: {defect.class_name} ({defect.key})",
        description="\n".join(lines),
        topic_type=DEFECT_TOPIC,
        labels=("defect", defect.class_name),
        selected_guids=(host,) if host and _IFC_GUID.fullmatch(host) else (),
        created_at=defect.first_seen_at,
        evidence=defect.evidence,
    )


def _guid(report: MissionReport, key: str) -> uuid.UUID:
    return uuid.uuid5(_TOPIC_NAMESPACE, f"mission:{report.mission_id}:{key}")


def _author(report: MissionReport) -> str:
    return f"insitu robot {report.robot_name}" if report.robot_name else "insitu"


def _extensions(issues: list[_Issue], author: str) -> mdl.Extensions:
    labels = sorted({label for issue in issues for label in issue.labels})
    return mdl.Extensions(
        topic_types=mdl.ExtensionsTopicTypes(topic_type=[MISSING_TOPIC, DEFECT_TOPIC]),
        topic_statuses=mdl.ExtensionsTopicStatuses(topic_status=[TOPIC_STATUS]),
        topic_labels=mdl.ExtensionsTopicLabels(topic_label=labels),
        users=mdl.ExtensionsUsers(user=[author]),
    )


def _header(report: MissionReport) -> mdl.Header | None:
    if not report.model_name:
        return None
    return mdl.Header(files=mdl.HeaderFiles(file=[mdl.File(filename=report.model_name)]))


def _topic(guid: str, issue: _Issue, author: str, viewpoints: mdl.TopicViewpoints | None) -> mdl.Topic:
    return mdl.Topic(
        guid=guid,
        topic_type=issue.topic_type,
        topic_status=TOPIC_STATUS,
        title=issue.title,
        labels=mdl.TopicLabels(label=list(issue.labels)),
        creation_date=XmlDateTime.from_datetime(issue.created_at),
        creation_author=author,
        description=issue.description,
        viewpoints=viewpoints,
    )


def _visualization_info(guid: str, selected_guids: tuple[str, ...], view: CameraView) -> mdl.VisualizationInfo:
    selection = mdl.ComponentSelection(component=[mdl.Component(ifc_guid=g) for g in selected_guids])
    return mdl.VisualizationInfo(
        guid=guid,
        components=mdl.Components(selection=selection, visibility=mdl.ComponentVisibility(default_visibility=True)),
        perspective_camera=perspective_camera(view),
    )
