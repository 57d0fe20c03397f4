"""The BCF 3.0 export: every file validates against buildingSMART's schemas (../shared/data/bcf-3.0), one topic
per missing item or defect, the viewpoint at the robot camera's real pose and field of view, the item
selected, the frame as snapshot."""

from __future__ import annotations

import dataclasses
import io
import math
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import xmlschema
from bcf.v3.bcfxml import BcfXml

from app.bim.building import Component
from app.bim.ifc import read_ifc
from app.core.problems import InputError
from app.inspection.bcf import SNAPSHOT_MAX_PX, perspective_camera, snapshot_png, to_bcfzip
from app.inspection.bim_filter import expected_view
from app.inspection.report import Evidence, item_report
from app.inspection.verdicts import ItemVerdict
from app.vision.camera import Camera
from tests.conftest import shared_data
from tests.inspection.sample_report import CAMERA, MISSING_GUIDS, STARTED_AT, WALL_GUID, sample_report

BCF_SCHEMAS = Path(__file__).resolve().parents[3] / "shared" / "data" / "bcf-3.0"
SCHEMA_OF = {  # which XSD each file of a BCF 3.0 zip answers to (the schemas' README)
    "bcf.version": "version.xsd",
    "extensions.xml": "extensions.xsd",
    "project.bcfp": "project.xsd",
    "documents.xml": "documents.xsd",
    ".bcf": "markup.xsd",
    ".bcfv": "visinfo.xsd",
}


@pytest.fixture(scope="module")
def schemas() -> dict[str, xmlschema.XMLSchema]:
    folder = shared_data(BCF_SCHEMAS, "the buildingSMART BCF 3.0 schemas")
    return {name: xmlschema.XMLSchema(str(folder / name)) for name in set(SCHEMA_OF.values())}


@pytest.fixture(scope="module")
def bcfzip() -> zipfile.ZipFile:
    return zipfile.ZipFile(io.BytesIO(to_bcfzip(sample_report())))


def schema_name(path: str) -> str | None:
    name = path.rsplit("/", 1)[-1]
    return SCHEMA_OF.get(name) or SCHEMA_OF.get("." + name.rsplit(".", 1)[-1])


def topics(bcfzip: zipfile.ZipFile) -> dict[str, ET.Element]:
    """Each topic folder's parsed markup."""
    return {
        path.split("/")[0]: ET.fromstring(bcfzip.read(path))
        for path in bcfzip.namelist()
        if path.endswith("/markup.bcf")
    }


def test_every_xml_file_validates_against_its_schema(bcfzip, schemas):
    names = bcfzip.namelist()
    assert {"bcf.version", "extensions.xml", "project.bcfp"} <= set(names)
    checked = 0
    for path in names:
        if path.endswith(".png"):
            continue
        schema = schema_name(path)
        assert schema is not None, f"{path} has no schema"
        schemas[schema].validate(bcfzip.read(path))
        checked += 1
    assert checked == 3 + 2 * 4  # the top-level files, then a markup and a viewpoint per topic
    assert ET.fromstring(bcfzip.read("bcf.version")).get("VersionId") == "3.0"


def test_the_schemas_refuse_a_broken_viewpoint(bcfzip, schemas):
    """The validation above can fail: a viewpoint without its camera does not pass."""
    path = next(p for p in bcfzip.namelist() if p.endswith(".bcfv"))
    root = ET.fromstring(bcfzip.read(path))
    root.remove(root.find("PerspectiveCamera"))
    with pytest.raises(xmlschema.XMLSchemaValidationError):
        schemas["visinfo.xsd"].validate(ET.tostring(root))


def test_one_topic_per_missing_item_and_per_defect(bcfzip):
    report = sample_report()
    missing = [item for item in report.items if item.status == "not_installed"]
    markups = topics(bcfzip)
    assert len(markups) == len(missing) + len(report.defects) == 4  # materials are no topics
    types = sorted(m.find("Topic").get("TopicType") for m in markups.values())
    assert types == ["Defect", "Defect", "Missing component", "Missing component"]
    for folder, markup in markups.items():
        topic = markup.find("Topic")
        assert topic.get("Guid") == folder and uuid.UUID(folder)
        assert topic.get("TopicStatus") == "Open"
        assert markup.find("Header/Files/File/Filename").text == "sample-flat.ifc"
    titles = {m.find("Topic/Title").text for m in markups.values()}
    assert 'Not installed: IfcWindow Window "W2" <south>' in titles
    allowed = ET.fromstring(bcfzip.read("extensions.xml"))
    assert {t.text for t in allowed.iter("TopicType")} >= set(types)
    labels = {label.text for m in markups.values() for label in m.iter("Label")}
    assert labels <= {t.text for t in allowed.iter("TopicLabel")}


def test_topics_keep_their_guids_when_exported_again(bcfzip):
    again = zipfile.ZipFile(io.BytesIO(to_bcfzip(sample_report())))
    assert sorted(topics(again)) == sorted(topics(bcfzip))
    other = dataclasses.replace(sample_report(), mission_id=43)
    assert not set(topics(zipfile.ZipFile(io.BytesIO(to_bcfzip(other))))) & set(topics(bcfzip))


def test_a_bcf_reader_opens_every_topic_at_its_snapshot(tmp_path):
    """bcf-client's reader (what BlenderBIM uses) reads the zip back: the topics, titles, selections, snapshots."""
    report = sample_report()
    path = tmp_path / "mission.bcfzip"
    path.write_bytes(to_bcfzip(report))
    bcf = BcfXml.load(path)
    assert (bcf.version.version_id, bcf.project.name) == ("3.0", "demo")
    read = {}
    for topic in bcf.topics.values():
        (viewpoint,) = topic.viewpoints.values()
        selection = viewpoint.visualization_info.components.selection.component
        read[topic.topic.title] = ([c.ifc_guid for c in selection], viewpoint.snapshot[:8])
    assert read == {
        'Not installed: IfcWindow Window "W2" <south>': ([MISSING_GUIDS[0]], b"\x89PNG\r\n\x1a\n"),
        "Not installed: IfcFlowTerminal Outlet, kitchen": ([MISSING_GUIDS[1]], b"\x89PNG\r\n\x1a\n"),
        "Defect: crack (crack:1)": ([WALL_GUID], b"\x89PNG\r\n\x1a\n"),
        "Defect: tile defect (tile defect:2)": ([], b"\x89PNG\r\n\x1a\n"),
    }


def viewpoint_of(bcfzip: zipfile.ZipFile, folder: str, markup: ET.Element) -> ET.Element:
    entry = markup.find("Topic/Viewpoints/ViewPoint")
    root = ET.fromstring(bcfzip.read(f"{folder}/{entry.find('Viewpoint').text}"))
    assert root.get("Guid") == entry.get("Guid")
    return root


def xyz(element: ET.Element) -> np.ndarray:
    return np.array([float(element.find(axis).text) for axis in "XYZ"])


def test_viewpoint_is_the_robot_camera_with_the_item_selected_and_its_frame(bcfzip):
    report = sample_report()
    by_selection = {}
    for folder, markup in topics(bcfzip).items():
        visinfo = viewpoint_of(bcfzip, folder, markup)
        selected = [c.get("IfcGuid") for c in visinfo.findall("Components/Selection/Component")]
        by_selection[tuple(selected)] = (folder, markup, visinfo)
    expected = {
        **{(item.guid,): item.evidence for item in report.items if item.status == "not_installed"},
        (WALL_GUID,): report.defects[0].evidence,
        (): report.defects[1].evidence,  # a defect on no known element selects nothing
    }
    assert set(by_selection) == set(expected) and {(g,) for g in MISSING_GUIDS} < set(by_selection)
    for key, evidence in expected.items():
        folder, markup, visinfo = by_selection[key]
        T = np.array(evidence.view.T_building_camera)
        camera = visinfo.find("PerspectiveCamera")
        assert np.abs(xyz(camera.find("CameraViewPoint")) - T[:3, 3]).max() <= 1e-9
        assert np.abs(xyz(camera.find("CameraDirection")) - T[:3, 2]).max() <= 1e-9
        assert np.abs(xyz(camera.find("CameraUpVector")) + T[:3, 1]).max() <= 1e-9
        fov = float(camera.find("FieldOfView").text)
        assert abs(fov - math.degrees(2 * math.atan(CAMERA.height / (2 * CAMERA.K[1, 1])))) <= 1e-9
        aspect = float(camera.find("AspectRatio").text)
        assert aspect == pytest.approx(1280 * 905.0 / (960 * 910.0), abs=1e-12)
        snapshot = markup.find("Topic/Viewpoints/ViewPoint/Snapshot").text
        png = bcfzip.read(f"{folder}/{snapshot}")
        assert png.startswith(b"\x89PNG\r\n\x1a\n")
        image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        frame = cv2.imdecode(np.frombuffer(evidence.frame_jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == frame.shape == (960, 1280, 3)
        assert np.array_equal(image, frame)  # the frame itself, losslessly


def test_camera_direction_is_not_a_fixed_axis():
    """Turned cameras give turned directions: the camera's z and -y, not the building's axes."""
    report = sample_report()
    directions = {
        tuple(np.round(xyz_of(perspective_camera(i.evidence.view).camera_direction), 6)) for i in report.items[:4]
    }
    assert len(directions) == 4
    view = report.items[1].evidence.view  # yawed 35 degrees, pitched 4 down
    camera = perspective_camera(view)
    forward = xyz_of(camera.camera_direction)
    assert math.degrees(math.atan2(forward[1], forward[0])) == pytest.approx(35.0, abs=1e-9)
    assert math.degrees(math.asin(-forward[2])) == pytest.approx(4.0, abs=1e-9)
    assert xyz_of(camera.camera_up_vector)[2] == pytest.approx(math.cos(math.radians(4.0)), abs=1e-12)


def xyz_of(vector) -> np.ndarray:
    return np.array([vector.x, vector.y, vector.z])


def test_a_camera_that_is_no_rigid_transform_is_refused():
    view = sample_report().items[1].evidence.view
    T = np.array(view.T_building_camera)
    T[:3, :3] *= 2.0
    with pytest.raises(InputError, match="rigid"):
        perspective_camera(dataclasses.replace(view, T_building_camera=tuple(map(tuple, T))))


def test_large_frames_are_scaled_to_bcf_snapshot_size():
    image = np.zeros((2000, 3000, 3), np.uint8)
    _, jpeg = cv2.imencode(".jpg", image)
    png = cv2.imdecode(np.frombuffer(snapshot_png(jpeg.tobytes()), np.uint8), cv2.IMREAD_COLOR)
    assert png.shape == (1000, SNAPSHOT_MAX_PX, 3)


def test_a_mission_with_nothing_missing_exports_no_topic(schemas):
    report = sample_report()
    report = dataclasses.replace(report, items=report.items[:1], defects=())
    bcfzip = zipfile.ZipFile(io.BytesIO(to_bcfzip(report)))
    assert sorted(bcfzip.namelist()) == ["bcf.version", "extensions.xml", "project.bcfp"]
    for path in bcfzip.namelist():
        schemas[schema_name(path)].validate(bcfzip.read(path))


REPO = Path(__file__).resolve().parents[2]
SMALL_CAMERA = Camera.from_intrinsics(fx=520.0, fy=520.0, cx=319.5, cy=239.5, width=640, height=480)


def item_centre(part: Component) -> np.ndarray:
    """The centre of the item's face: its position is the bottom of its footprint's centre."""
    return part.position + np.array([0.0, 0.0, part.height_m / 2])


def facing_pose(part: Component, distance_m: float) -> np.ndarray:
    """T_building_camera of a level camera `distance_m` in front of the item, looking at its centre."""
    centre = item_centre(part)
    z = -part.normal
    y = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = centre + distance_m * part.normal
    return T


@pytest.fixture(scope="module", params=["sample-flat", "duplex"])
def model(request) -> tuple[str, list[Component]]:
    if request.param == "sample-flat":
        path = REPO / "examples" / "sample-flat.ifc"
    else:
        path = shared_data(BCF_SCHEMAS.parent / "ifc" / "duplex.ifc", "the duplex IFC model")
    return path.name, read_ifc(path, classes=("IfcDoor", "IfcWindow")).components


def test_every_door_and_window_of_a_real_model_missing_gives_valid_topics(model, schemas):
    """Real IfcGuids, names and storeys (duplex: 14 doors and 24 windows) through the whole export."""
    filename, parts = model
    assert parts
    if filename == "duplex.ifc":
        assert len(parts) == 14 + 24
    _, frame = cv2.imencode(".jpg", np.full((480, 640, 3), 128, np.uint8))
    items = []
    for seq, part in enumerate(parts):
        verdict = ItemVerdict(part.guid, "not_installed", 0.0, 0.0, None, None, None, None, "nothing at its goal")
        pose = facing_pose(part, 2.0)
        expected = expected_view(part, SMALL_CAMERA, pose).box_px  # the crop: where the BIM puts the item
        assert expected is not None
        seen = Evidence.of(seq, STARTED_AT, SMALL_CAMERA, pose, frame.tobytes(), expected)
        assert seen.crop_jpeg is not None
        items.append(item_report(part, verdict, STARTED_AT, seen))
    report = dataclasses.replace(sample_report(), model_name=filename, items=tuple(items), defects=())
    bcfzip = zipfile.ZipFile(io.BytesIO(to_bcfzip(report)))
    for path in bcfzip.namelist():
        if not path.endswith(".png"):
            schemas[schema_name(path)].validate(bcfzip.read(path))
    markups = topics(bcfzip)
    assert len(markups) == len(parts)
    by_guid = {part.guid: part for part in parts}
    for folder, markup in markups.items():
        visinfo = viewpoint_of(bcfzip, folder, markup)
        (selected,) = [c.get("IfcGuid") for c in visinfo.findall("Components/Selection/Component")]
        part = by_guid.pop(selected)
        camera = visinfo.find("PerspectiveCamera")
        # the view's axis runs through the item's centre, 2 m ahead, and the view is upright
        ahead = xyz(camera.find("CameraViewPoint")) + 2.0 * xyz(camera.find("CameraDirection"))
        assert np.abs(ahead - item_centre(part)).max() <= 1e-9
        assert np.abs(xyz(camera.find("CameraUpVector")) - [0.0, 0.0, 1.0]).max() <= 1e-12
    assert by_guid == {}
