"""The assembly commands end to end on files: layout JSON, plan file, plan check exit codes."""

from __future__ import annotations

import json

from app.assembly.plan_format import parse
from app.cli import main

from .conftest import EXAMPLE
from .walls import arc_wall


def test_design_layout_json_has_the_issue_shape(capsys):
    assert main(["design", "layout", str(EXAMPLE), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["courses"] == 3 and len(report["blocks"]) == 24
    first = report["blocks"][0]
    assert set(first) >= {"name", "course", "position_m", "yaw_deg"} and first["name"] == "c0b0"
    assert report["collisions"] == [] and report["unsupported"] == ["c1b7", "c2b0"]


def test_design_plan_writes_a_plan_that_checks_clean(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    assert main(["design", "plan", str(EXAMPLE), "-o", str(plan)]) == 0
    assert len(parse(plan.read_text()).steps) == 9 * 24
    assert main(["plan", "check", str(plan), "--design", str(EXAMPLE), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    site = "base pose: the simulator's site; staging: the design's"
    assert report == {"ok": True, "steps_checked": 216, "placed": 24, "failures": [], "site": site}
    assert main(["plan", "check", str(plan), "--design", str(EXAMPLE)]) == 0
    assert capsys.readouterr().out == f"checked on {site}\n216 steps checked, 0 failing, 24 placed\n"


def test_plan_check_from_too_far_names_steps_and_exits_1(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    main(["design", "plan", str(EXAMPLE), "-o", str(plan)])
    code = main(
        [
            "plan",
            "check",
            str(plan),
            "--design",
            str(EXAMPLE),
            "--base-pose",
            "-3000",
            "0",
            "0",
            "0",
            "0",
            "0",
            "--json",
        ]
    )
    report = json.loads(capsys.readouterr().out)
    assert code == 1 and not report["ok"]
    main(["plan", "check", str(plan), "--design", str(EXAMPLE), "--base-pose", "-3000", "0", "0", "0", "0", "0"])
    lines = capsys.readouterr().out.splitlines()
    # The camera is on the robot's base: moved 3 m away, it sees no staged block; those come first.
    staging = [f for f in report["failures"] if f["reason"] == "staging"]
    assert len(staging) == 24 and "outside the base camera's view" in staging[0]["detail"]
    first = next(f for f in report["failures"] if f["reason"] != "staging")
    assert first["line"] == 3 and first["reason"] == "unreachable" and first["block"] == "block100"
    assert lines[1 + 24].startswith(
        "line 3: Goto block100 0.00 0.00 300.00 0.00 0.00 0.00: unreachable [block100 at 600 -1000 320 0 0 0]: out of"
    )


def test_colliding_design_is_not_planned_unless_allowed(tmp_path, capsys):
    design = tmp_path / "tight.json"
    design.write_text(json.dumps(arc_wall(0.5, 120)))
    plan = tmp_path / "plan.txt"
    assert main(["design", "plan", str(design), "-o", str(plan)]) == 2
    assert "colliding pair(s): c0b0/c0b1" in capsys.readouterr().err and not plan.exists()
    assert main(["design", "plan", str(design), "-o", str(plan), "--allow-collisions"]) == 0
    assert plan.read_text().startswith("# c0b0 from block0\n")


def test_bad_inputs_exit_2_with_the_place(tmp_path, capsys):
    bad_plan = tmp_path / "bad.txt"
    bad_plan.write_text("Gripper 0\nGoto building 1 2 3\n")
    assert main(["plan", "check", str(bad_plan)]) == 2
    assert "line 2, column 20" in capsys.readouterr().err
    bad_design = tmp_path / "bad.json"
    bad_design.write_text(json.dumps({**arc_wall(2.0, 40), "gap_m": -1}))
    assert main(["design", "layout", str(bad_design), "--json"]) == 2
    assert "gap_m: must be at least 0.0" in capsys.readouterr().err
