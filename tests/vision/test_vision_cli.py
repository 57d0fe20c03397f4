"""The vision commands end to end on rendered images written to disk: formats as CONVENTIONS.md says."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from app.geometry.transforms import T_from_xyzabc, apply
from app.vision.bundles import BUNDLE_DIR, building_marker
from app.vision.camera import Camera
from app.vision.tag_images import tag_image
from sim.fiducials import bundle_quads, tag_quad
from sim.render import Renderer, Scene
from tests.vision.conftest import IMAGING, FloorMarker


def _run(capsys: pytest.CaptureFixture, *argv: str) -> tuple[int, list[dict], str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, [json.loads(line) for line in out.splitlines() if line.startswith("{")], err


@pytest.fixture
def camera_json(tmp_path: Path, camera: Camera) -> str:
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(camera.to_json()))
    return str(path)


def test_tags_render_writes_the_official_image(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "tag.png"
    assert main(["tags", "render", "42", "--size-px", "120", "-o", str(out)]) == 0
    np.testing.assert_array_equal(cv2.imread(str(out), cv2.IMREAD_GRAYSCALE), tag_image(42, 120))
    assert main(["tags", "render", "587", "--size-px", "120", "-o", str(out)]) == 2
    assert "0..586" in capsys.readouterr().err


def test_tags_detect_prints_one_object_per_image(
    tmp_path: Path, renderer: Renderer, camera_json: str, capsys: pytest.CaptureFixture
) -> None:
    marker = building_marker()
    T_camera_marker = T_from_xyzabc((0.1, 0.0, 2.2), (0, 20, 0))
    paths = []
    for i, extra in enumerate(([], [tag_quad(9, 0.1, T_from_xyzabc((-0.8, -0.5, 0.0), (0, 0, 0)))])):
        path = tmp_path / f"frame{i}.png"
        image = renderer.render(Scene([*bundle_quads(marker, np.eye(4)), *extra], 90), T_camera_marker, IMAGING)
        cv2.imwrite(str(path), image)
        paths.append(str(path))
    bundle = str(BUNDLE_DIR / "building-marker.json")
    code, objects, _ = _run(
        capsys, "tags", "detect", *paths, "--camera", camera_json, "--tag-size", "0.1", "--bundle", bundle, "--json"
    )
    assert code == 0 and [o["image"] for o in objects] == paths
    assert set(objects[0]) == {"image", "tags", "bundles", "elapsed_ms"}
    assert [t["id"] for t in objects[0]["tags"]] == [0, 1, 2, 3]
    assert [t["id"] for t in objects[1]["tags"]] == [0, 1, 2, 3, 9]
    assert set(objects[0]["tags"][0]) == {"id", "T_camera_tag", "reprojection_rms_px", "ambiguous"}
    (pose,) = objects[1]["bundles"]
    assert pose["name"] == "building-marker"
    np.testing.assert_allclose(np.array(pose["T_camera_bundle"])[:3, 3], T_camera_marker[:3, 3], atol=3e-3)
    tag9 = objects[1]["tags"][-1]
    np.testing.assert_allclose(
        np.array(tag9["T_camera_tag"])[:3, 3], apply(T_camera_marker, [-0.8, -0.5, 0.0]), atol=0.02
    )
    code, _, err = _run(capsys, "tags", "detect", "missing.png", "--camera", camera_json, "--tag-size", "0.1")
    assert code == 2 and "no such file" in err


def test_calibrate_commands(
    tmp_path: Path,
    camera: Camera,
    camera_json: str,
    rig_pngs: list[tuple[str, bytes]],
    floor_marker: FloorMarker,
    capsys: pytest.CaptureFixture,
) -> None:
    rig_paths = []
    for name, png in rig_pngs:
        (tmp_path / name).write_bytes(png)
        rig_paths.append(str(tmp_path / name))
    code, (intrinsics,), _ = _run(
        capsys, "calibrate", "intrinsics", "--rig", str(BUNDLE_DIR / "calibration-rig.json"), *rig_paths, "--json"
    )
    assert code == 0
    assert set(intrinsics) == {"K", "dist", "rms_px", "std", "images_used"}
    assert set(intrinsics["std"]) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}
    assert intrinsics["images_used"] == rig_paths
    assert abs(intrinsics["K"][0][0] / camera.fx - 1) < 0.005

    files = {}
    for name, T_base_marker in (
        ("cal", floor_marker.on_floor(1.5, -0.2)),
        ("new", floor_marker.on_floor(1.4, 0.1, 0.02)),
    ):
        cv2.imwrite(str(tmp_path / f"{name}.png"), floor_marker.image(T_base_marker))
        points = floor_marker.points_json(floor_marker.pinpointed(T_base_marker, 2e-4, seed=len(files)))
        (tmp_path / f"{name}-points.json").write_text(json.dumps(points))
        files[name] = (str(tmp_path / f"{name}.png"), str(tmp_path / f"{name}-points.json"))
    marker_path = str(BUNDLE_DIR / "building-marker.json")
    common = ["--camera", camera_json, "--marker", marker_path]
    code, (extrinsics,), _ = _run(
        capsys, "calibrate", "extrinsics", *common, "--points", files["cal"][1], files["cal"][0], "--json"
    )
    assert code == 0 and set(extrinsics) == {"T_base_camera", "reprojection_rms_px", "registration_rms_mm"}
    T_base_camera = np.array(extrinsics["T_base_camera"])
    np.testing.assert_allclose(T_base_camera[:3, 3], floor_marker.T_base_camera[:3, 3], atol=5e-3)
    extrinsics_path = tmp_path / "extrinsics.json"
    extrinsics_path.write_text(json.dumps({"T_base_camera": extrinsics["T_base_camera"]}))
    validate = ["calibrate", "validate", *common, "--extrinsics", str(extrinsics_path), "--points", files["new"][1]]
    code, (validation,), _ = _run(capsys, *validate, files["new"][0], "--json")
    assert code == 0 and set(validation) == {"residual_mm"} and validation["residual_mm"] < 1.0
    # Two placements of the marker, adjusted together.
    placed_twice = [*common, "--points", files["cal"][1], files["cal"][0], "--placement", *files["new"]]
    code, found, err = _run(capsys, "calibrate", "extrinsics", *placed_twice, "--json")
    assert code == 0 and len(found) == 1, err
    [both] = found
    np.testing.assert_allclose(np.array(both["T_base_camera"])[:3, 3], floor_marker.T_base_camera[:3, 3], atol=5e-3)
    with pytest.raises(SystemExit, match="2"):  # a placement needs its image and its points
        _run(capsys, "calibrate", "extrinsics", *placed_twice[:-1])
    assert "--placement" in capsys.readouterr().err

    # Degenerate: three pinpointed points; a planar marker as the rig for DLT; too few images.
    three = tmp_path / "three.json"
    three.write_text(json.dumps({"points": json.loads(Path(files["cal"][1]).read_text())["points"][:3]}))
    code, _, err = _run(capsys, "calibrate", "extrinsics", *common, "--points", str(three), files["cal"][0])
    assert code == 2 and "at least 4" in err
    code, _, err = _run(capsys, "calibrate", "intrinsics", "--rig", marker_path, *rig_paths[:2])
    assert code == 2 and "at least 3" in err
