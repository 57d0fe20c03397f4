"""The mission report: JSON reads back equal, CSV rows, printable HTML, and what the runner's helpers compute."""

from __future__ import annotations

import base64
import csv
import dataclasses
import io
import json
import math
import re
import xml.etree.ElementTree as ET
from datetime import datetime, timedelta
from html.parser import HTMLParser

import cv2
import numpy as np
import pytest

from app.core.problems import InputError
from app.inspection.report import CSV_COLUMNS, CameraView, MissionReport, crop_jpeg, item_report
from app.inspection.verdicts import ItemVerdict
from tests.inspection.sample_report import CAMERA, STARTED_AT, WALL_GUID, component, frame_jpeg, sample_report


def decode(jpeg: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image


def test_json_round_trip_is_equal_through_text_and_object():
    report = sample_report()
    body = report.to_json()
    text = json.dumps(body)
    assert MissionReport.from_json(text) == report
    assert MissionReport.from_json(json.loads(text)) == report
    item = body["items"][0]
    assert base64.b64decode(item["evidence"]["frame_jpeg"]) == report.items[0].evidence.frame_jpeg
    assert item["observed_at"] == "2026-12-17T09:00:01Z"
    assert item["evidence"]["view"]["T_building_camera"] == [
        list(r) for r in report.items[0].evidence.view.T_building_camera
    ]


def test_from_json_names_every_bad_field():
    body = sample_report().to_json()
    body["items"][0]["confidence"] = 1.5
    body["items"][1]["observed_at"] = "2026-12-17T09:00:00"  # no UTC offset
    body["items"][2]["evidence"]["frame_jpeg"] = base64.b64encode(b"\x89PNG not a jpeg").decode()
    body["items"][3]["status"] = "maybe"
    body["defects"][0]["unknown_field"] = 1
    with pytest.raises(InputError) as caught:
        MissionReport.from_json(body)
    locs = {problem.loc for problem in caught.value.problems}
    assert ("items", 0, "confidence") in locs
    assert ("items", 1, "observed_at") in locs
    assert ("items", 2, "evidence", "frame_jpeg") in locs
    assert ("items", 3, "status") in locs
    assert ("defects", 0, "unknown_field") in locs
    with pytest.raises(InputError, match="not JSON"):
        MissionReport.from_json("{")


def test_from_json_refuses_a_false_detection_among_items_and_an_item_twice():
    body = sample_report().to_json()
    body["items"][0]["status"] = "false_detection"
    body["items"][2]["guid"] = body["items"][1]["guid"]
    body["false_detections"][0]["status"] = "installed"
    with pytest.raises(InputError) as caught:
        MissionReport.from_json(body)
    assert {p.loc for p in caught.value.problems} == {
        ("items", 0, "status"),
        ("items", 2, "guid"),
        ("false_detections", 0, "status"),
    }


def number(cell: str) -> float | None:
    return None if cell == "" else float(cell)


def test_csv_parses_back_to_one_row_per_item_then_false_detections():
    report = sample_report()
    text = report.to_csv()
    assert text.count("\r\n") == 1 + len(report.items) + len(report.false_detections)  # RFC 4180 line ends
    rows = list(csv.reader(io.StringIO(text, newline="")))
    assert tuple(rows[0]) == CSV_COLUMNS
    parsed = [dict(zip(CSV_COLUMNS, row, strict=True)) for row in rows[1:]]
    expected = [*report.items, *report.false_detections]
    assert [row["guid"] for row in parsed] == [item.guid for item in expected]
    for row, item in zip(parsed, expected, strict=True):
        assert row["name"] == item.name  # quotes, commas and angle brackets survive
        assert row["status"] == item.status
        assert float(row["confidence"]) == item.confidence
        assert float(row["coverage"]) == item.coverage
        position = tuple(number(row[k]) for k in ("x_m", "y_m", "z_m"))
        assert position == (item.position_building_m or (None, None, None))
        assert number(row["localisation_error_m"]) == item.localisation_error_m
        assert datetime.fromisoformat(row["observed_at"]) == item.observed_at
        assert row["frame_seq"] == (str(item.evidence.frame_seq) if item.evidence else "")
    assert parsed[1]["name"] == 'Window "W2" <south>' and parsed[2]["name"] == "Outlet, kitchen"


class _Balance(HTMLParser):
    """Checks that every element HTML does not leave open is closed in order; records text and images."""

    VOID = frozenset({"meta", "img", "br", "hr", "link", "input"})

    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.text: list[str] = []
        self.images: list[str] = []
        self.ids: list[str] = []

    def handle_starttag(self, tag, attrs):
        attributes = dict(attrs)
        if "id" in attributes:
            self.ids.append(attributes["id"])
        if tag == "img":
            self.images.append(attributes["src"])
        if tag == "link" or (tag == "script" and "src" in attributes):
            raise AssertionError("an external resource")
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        self.handle_starttag(tag, attrs)
        if tag not in self.VOID:
            self.stack.pop()

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes {self.stack[-1:]}"
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def test_html_is_well_formed_and_shows_every_item_with_its_status_and_crop():
    report = sample_report()
    page = report.to_html()
    ET.fromstring(page.removeprefix("<!DOCTYPE html>"))  # well-formed as XML too
    parser = _Balance()
    parser.feed(page)
    parser.close()
    assert parser.stack == []
    text = " ".join(parser.text)
    for item in (*report.items, *report.false_detections):
        assert f"item-{item.guid}" in parser.ids
        assert item.guid in text
        section = page[page.index(f'id="item-{item.guid}"') :].split("</section>")[0]
        assert f'class="status {item.status}"' in section
    assert 'Window "W2" <south>' in text  # escaped in the page, text again once parsed
    found = (*report.defects, *report.materials)
    assert {f"finding-{f.key}" for f in found} | {"worker-1"} <= set(parser.ids)
    assert "cement bag" in text and "Worker 1 Helmet present Vest missing" in text
    # the summary counts each status
    counts = report.counts_by_status()
    assert counts == {"installed": 1, "not_installed": 2, "false_detection": 1, "needs_review": 1, "unreachable": 1}
    summary = page.split("<h2>Checklist items</h2>")[0]
    rows = re.findall(r'<td class="status (\w+)">[^<]+</td><td class="number">(\d+)</td>', summary)
    assert {status: int(count) for status, count in rows} == counts
    assert '<td>Defects</td><td class="number">2</td>' in summary
    assert '<td>Materials</td><td class="number">1</td>' in summary
    assert '<td>Workers</td><td class="number">1</td>' in summary
    # crops are inline JPEGs, nothing is fetched
    sources = [s for s in parser.images if s.startswith("data:image/jpeg;base64,")]
    assert (
        len(sources) == len(parser.images) == 4 + 1 + 2 + 1 + 1
    )  # seen items, false detection, defects, material, worker
    assert (
        decode(base64.b64decode(sources[0].split(",", 1)[1])).shape == decode(report.items[0].evidence.crop_jpeg).shape
    )
    assert "http://" not in page and "https://" not in page
    assert "@media print" in page


def test_crop_is_the_box_with_its_margin_clipped_to_the_frame():
    frame = frame_jpeg(1)
    assert decode(crop_jpeg(frame, (500.0, 300.0, 780.0, 760.0))).shape == (460 + 230 + 1, 280 + 140 + 1, 3)
    assert decode(crop_jpeg(frame, (0.0, 0.0, 100.0, 40.0), margin=0.5)).shape == (40 + 20 + 1, 100 + 50 + 1, 3)
    with pytest.raises(InputError, match="outside"):
        crop_jpeg(frame, (2000.0, 10.0, 2100.0, 50.0))
    with pytest.raises(InputError, match="decodable"):
        crop_jpeg(b"\xff\xd8 not really", (0.0, 0.0, 10.0, 10.0))


def test_camera_view_keeps_the_pose_and_gives_the_vertical_field_of_view():
    T = np.eye(4)
    T[:3, 3] = (1.0, 2.0, 3.0)
    view = CameraView.of(CAMERA, T)
    assert np.array_equal(np.array(view.T_building_camera), T)
    assert np.array_equal(np.array(view.K), CAMERA.K)
    assert (view.width, view.height) == (1280, 960)
    assert view.vertical_fov_deg == pytest.approx(math.degrees(2 * math.atan(960 / (2 * 905.0))), abs=1e-12)
    assert view.vertical_fov_deg == pytest.approx(55.89, abs=0.01)


def test_item_report_takes_the_bim_names_and_the_verdict():
    part = component("2O2Fr$t4X7Zf8NOew3FLOH", "IfcDoor", "Door D1")
    verdict = ItemVerdict(part.guid, "installed", 0.9, 0.1, (1.0, 2.0, 3.0), 0.02, (1, 2, 3, 4), 7, "seen")
    observed = datetime.fromisoformat("2026-12-17T10:00:00+00:00")
    line = item_report(part, verdict, observed)
    assert (line.guid, line.ifc_class, line.name, line.storey) == (part.guid, "IfcDoor", "Door D1", "Level 1")
    assert (line.status, line.confidence, line.coverage, line.localisation_error_m) == ("installed", 0.9, 0.1, 0.02)
    assert line.position_building_m == (1.0, 2.0, 3.0) and line.evidence is None
    with pytest.raises(InputError, match="another item"):
        item_report(part, dataclasses.replace(verdict, guid="0Fm$7Vq9T3XBw5kz6RzB1c"), observed)


def test_findings_and_workers_come_from_the_pipeline_types():
    report = sample_report()
    crack = report.defects[0]
    assert (crack.key, crack.class_name, crack.host_guid, crack.sightings) == ("crack:1", "crack", WALL_GUID, 6)
    assert (crack.width_m, crack.height_m, crack.position_building_m) == (0.02, 0.45, (5.5, 0.0, 1.4))
    assert crack.first_seen_at == STARTED_AT + timedelta(seconds=8)
    assert crack.last_seen_at == STARTED_AT + timedelta(seconds=30)
    assert crack.first_seen_at.utcoffset() == timedelta(0)
    (worker,) = report.workers
    assert (worker.person, worker.helmet, worker.vest, worker.confidence) == (1, True, False, 0.8)
    assert worker.position_building_m == (3.0, 3.0, 0.0) and worker.evidence.box_px == (800.0, 200.0, 1000.0, 900.0)
